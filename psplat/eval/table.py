"""Markdown tables of metrics, rows side by side (e.g. "renders" vs "pseudo masks", or methods)."""

from __future__ import annotations

import math
from typing import Mapping, Sequence

DEFAULT_KEYS = ("pq", "sq", "rq", "miou", "macc", "mcov", "mwcov")

# Column headers as the paper prints them; unknown keys fall back to the key itself.
HEADERS = {"pq": "PQ", "sq": "SQ", "rq": "RQ", "miou": "mIoU", "macc": "mAcc", "mcov": "mCov",
           "mwcov": "mWCov", "pq_things": "PQ_th", "sq_things": "SQ_th", "rq_things": "RQ_th",
           "pq_stuff": "PQ_st", "sq_stuff": "SQ_st", "rq_stuff": "RQ_st"}


def _cell(v) -> str:
    # Missing/NaN metrics stay visible as "-" rather than a misleading 0.00.
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{100.0 * float(v):.2f}"


def format_metric_table(rows: Mapping[str, Mapping[str, float]],
                        keys: Sequence[str] = DEFAULT_KEYS, name_header: str = "") -> str:
    """rows: {row name: {metric key: value in [0, 1]}} -> Markdown table, values as % with 2 decimals.

    One line per row, in the mapping's order; columns follow `keys`.
    """
    header = [name_header] + [HEADERS.get(k, k) for k in keys]
    body = [[str(name)] + [_cell(r.get(k)) for k in keys] for name, r in rows.items()]
    widths = [max(len(line[i]) for line in [header] + body) for i in range(len(header))]

    def fmt(cells):
        out = [c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths))]
        return "| " + " | ".join(out) + " |"

    rule = "|" + "|".join([":" + "-" * (widths[0] + 1)] + ["-" * (w + 1) + ":" for w in widths[1:]]) + "|"
    return "\n".join([fmt(header), rule] + [fmt(b) for b in body])
