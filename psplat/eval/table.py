"""The one Markdown table formatter: the run summary, `psplat.tools.report` and the CLI all print with it."""

from __future__ import annotations

import math
from typing import Mapping, Sequence

from psplat.eval.metrics import METRIC_KEYS
from psplat.eval.protocols import PROTOCOLS, unprefixed

#: the columns of the paper's tables (and of the run summary)
DEFAULT_KEYS = ("pq", "sq", "rq", "miou", "macc", "mcov", "mwcov")
assert set(DEFAULT_KEYS) <= set(METRIC_KEYS)

# Column headers as the paper prints them; unknown keys fall back to the key itself.
HEADERS = {"pq": "PQ", "sq": "SQ", "rq": "RQ", "miou": "mIoU", "macc": "mAcc", "mcov": "mCov",
           "mwcov": "mWCov", "pq_things": "PQ_th", "sq_things": "SQ_th", "rq_things": "RQ_th",
           "pq_stuff": "PQ_st", "sq_stuff": "SQ_st", "rq_stuff": "RQ_st",
           "pq_pl": "PQ_pl", "sq_pl": "SQ_pl", "rq_pl": "RQ_pl", "match_iou": "TP IoU"}

# The run summary's scalar rows: (label, metrics.json key, format).
SUMMARY_ROWS = (("held-out PSNR (dB)", "test/psnr", "{:.2f}"), ("held-out SSIM", "test/ssim", "{:.4f}"),
                ("training wall time (s)", "train/wall_s", "{:.1f}"), ("steps", "train/steps", "{:.0f}"),
                ("Gaussians", "gaussians/count", "{:.0f}"))


def header_of(key: str) -> str:
    return HEADERS.get(key, key)


def is_missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def percent(v, sd=None) -> str:
    """A [0, 1] metric as % with 2 decimals (and ± its std); missing/NaN stays visible as "-"."""
    if is_missing(v):
        return "-"
    return f"{100.0 * float(v):.2f}" + ("" if sd is None else f" ± {100.0 * float(sd):.2f}")


def markdown(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    """Cells (strings) -> a Markdown table: first column left-aligned, the others right-aligned."""
    header = [str(h) for h in header]
    widths = [max(len(str(line[i])) for line in [header, *body]) for i in range(len(header))]

    def fmt(cells):
        out = [str(c).ljust(w) if i == 0 else str(c).rjust(w) for i, (c, w) in enumerate(zip(cells, widths))]
        return "| " + " | ".join(out) + " |"

    rule = "|" + "|".join([":" + "-" * (widths[0] + 1)] + ["-" * (w + 1) + ":" for w in widths[1:]]) + "|"
    return "\n".join([fmt(header), rule] + [fmt(b) for b in body])


def format_metric_table(rows: Mapping[str, Mapping[str, float]],
                        keys: Sequence[str] = DEFAULT_KEYS, name_header: str = "") -> str:
    """rows: {row name: {metric key: value in [0, 1]}} -> Markdown table, values as % with 2 decimals.

    One line per row, in the mapping's order; columns follow `keys`.
    """
    header = [name_header] + [header_of(k) for k in keys]
    return markdown(header, [[str(name)] + [percent(r.get(k)) for k in keys] for name, r in rows.items()])


def protocol_rows(metrics: Mapping[str, float], split: str = "test") -> dict[str, dict[str, float]]:
    """metrics.json keys -> {protocol: its unprefixed metrics} for each protocol that has keys there."""
    rows = {p: unprefixed(p, metrics, split) for p in PROTOCOLS}
    return {p: r for p, r in rows.items() if r}


def format_protocol_table(metrics: Mapping[str, float], split: str = "test",
                          keys: Sequence[str] = DEFAULT_KEYS) -> str:
    """One row per protocol found in a metrics.json mapping (psplat's `test/pq`, `test/panopticrecon/pq`, ...);
    a metric a protocol does not define shows as "-"."""
    return format_metric_table(protocol_rows(metrics, split), keys, name_header="protocol")


def format_summary(metrics: Mapping[str, float], keys: Sequence[str] = DEFAULT_KEYS) -> str:
    """The table printed at the end of a run: scalars, then renders vs pseudo masks, then (when the run
    scored more than one protocol) the renders under each protocol."""
    lines = ["", markdown(["metric", "value"], [[name, fmt.format(metrics[k])] for name, k, fmt in SUMMARY_ROWS
                                                 if k in metrics])]
    if "test/pq" in metrics:
        rows = {"renders": {k: metrics.get(f"test/{k}") for k in keys},
                "pseudo masks": {k: metrics.get(f"pseudo/{k}") for k in keys}}
        lines += ["", format_metric_table(rows, keys)]
    if len(protocol_rows(metrics)) > 1:
        lines += ["", format_protocol_table(metrics, keys=keys)]
    return "\n".join(lines)
