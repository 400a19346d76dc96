"""Turn a Hydra multirun folder into the paper's table layout (Markdown + CSV).

    python -m psplat.tools.report multirun/<date>/<time> [--csv table.csv] [--keys pq sq ...] [--over-seeds]

Each job folder holds `.hydra/overrides.yaml` (its cell of the sweep) and `metrics.json`; a
job that crashed (no metrics.json) is listed with its overrides and no figures.  With
--over-seeds, jobs that differ only in `seed=` become one row of mean ± sample std (n seeds).
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
from pathlib import Path

import yaml

from psplat.eval.table import DEFAULT_KEYS, header_of, markdown, percent

EXTRA = (("gaussians/count", "Gaussians", "{:.0f}"), ("train/peak_mem_mb", "peak MB", "{:.0f}"),
         ("train/step_ms", "step ms", "{:.0f}"), ("train/wall_s", "wall s", "{:.0f}"),
         ("test/psnr", "PSNR", "{:.2f}"))
HIDDEN_OVERRIDES = ("experiment=",)


def _job_dirs(root: Path) -> list[Path]:
    jobs = [p.parent.parent for p in root.rglob(".hydra/overrides.yaml")]
    return sorted(jobs, key=lambda p: (len(p.parts), p.name))


def _run_name(job: Path) -> str:
    overrides = yaml.safe_load((job / ".hydra" / "overrides.yaml").read_text()) or []
    shown = [o for o in overrides if not o.startswith(HIDDEN_OVERRIDES)]
    return " ".join(shown) or job.name


def collect(root: str | Path) -> list[dict]:
    """One row per job: {'run': overrides, 'metrics': {...} or None, 'dir': path}."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"multirun folder not found: {root}")
    jobs = _job_dirs(root)
    if not jobs:
        raise FileNotFoundError(f"{root}: no Hydra job folders (.hydra/overrides.yaml) inside")
    rows = []
    for job in jobs:
        m = job / "metrics.json"
        rows.append({"run": _run_name(job), "dir": str(job),
                     "metrics": json.loads(m.read_text()) if m.is_file() else None})
    return rows


def aggregate_seeds(rows: list[dict]) -> list[dict]:
    """Merge jobs whose overrides differ only in seed= into {'run', 'metrics': mean, 'std', 'n'}.

    Failed jobs (no metrics) are left out of the figures and counted in the row's name; a metric
    is averaged only over the seeds that report it.
    """
    groups: dict[str, list[dict]] = {}
    for r in rows:
        key = " ".join(t for t in r["run"].split() if not t.startswith("seed=")) or "(defaults)"
        groups.setdefault(key, []).append(r)
    out = []
    for key, members in groups.items():
        ok = [r["metrics"] for r in members if r["metrics"] is not None]
        values = {k: [m[k] for m in ok if k in m] for k in sorted({k for m in ok for k in m})}
        mean = {k: statistics.fmean(v) for k, v in values.items()}
        std = {k: statistics.stdev(v) if len(v) > 1 else 0.0 for k, v in values.items()}
        failed = len(members) - len(ok)
        run = f"{key} (n={len(ok)}" + (f", {failed} failed)" if failed else ")")
        out.append({"run": run, "metrics": mean if ok else None, "std": std, "n": len(ok),
                    "dir": ", ".join(r["dir"] for r in members)})
    return out


def _fmt(v, fmt="{:.2f}", sd=None) -> str:
    if v is None:
        return "-"
    return fmt.format(v) + ("" if sd is None else " ± " + fmt.format(sd))


def table(rows: list[dict], keys=DEFAULT_KEYS) -> tuple[str, list[list[str]]]:
    """Rows of collect()/aggregate_seeds() -> (Markdown, grid of cells with the header first)."""
    header = ["run"] + [header_of(k) for k in keys] + [h for _, h, _ in EXTRA]
    body = []
    for r in rows:
        m, sd = r["metrics"] or {}, r.get("std")
        cells = [r["run"]] + [percent(m.get(f"test/{k}"), sd and sd.get(f"test/{k}")) for k in keys]
        cells += [_fmt(m.get(k), fmt, sd=sd and sd.get(k)) for k, _, fmt in EXTRA]
        if r["metrics"] is None and "std" not in r:
            cells[0] += " (no metrics.json: failed?)"
        body.append(cells)
    return markdown(header, body), [header] + body


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("multirun_dir")
    ap.add_argument("--csv", help="also write the table as CSV here (default: <multirun_dir>/report.csv)")
    ap.add_argument("--keys", nargs="+", default=list(DEFAULT_KEYS))
    ap.add_argument("--over-seeds", action="store_true",
                    help="one row per configuration: mean ± std over the jobs' seed= values")
    args = ap.parse_args(argv)
    try:
        rows = collect(args.multirun_dir)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.over_seeds:
        rows = aggregate_seeds(rows)
    md, grid = table(rows, args.keys)
    print(md)
    out = Path(args.csv) if args.csv else Path(args.multirun_dir) / "report.csv"
    with open(out, "w", newline="") as f:
        csv.writer(f).writerows(grid)
    print(f"\nCSV: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
