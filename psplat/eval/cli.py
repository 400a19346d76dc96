"""Re-evaluate a saved export without retraining.

    python -m psplat.eval.cli EXPORT_DIR [--robust-threshold T] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .config import EvalConfig
from .export import read_export
from .metrics import evaluate_panoptic
from .table import format_metric_table

_TABLE_KEYS = ("pq", "sq", "rq", "pq_things", "pq_stuff", "miou", "macc", "mcov", "mwcov")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="psplat-eval", description=__doc__.strip().splitlines()[0])
    p.add_argument("export_dir", type=Path, help="folder written by psplat.eval.write_export")
    p.add_argument("--robust-threshold", type=float, default=EvalConfig.robust_threshold,
                   help="PQ drops classes under this pixel fraction in prediction or GT (0 keeps all)")
    p.add_argument("--json", type=Path, default=None, help="also write the metrics here")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        names, ps, pi, gs, gi, classes = read_export(args.export_dir)
    except (OSError, ValueError) as e:
        # A broken export is a user error: one readable line, not a traceback.
        print(f"psplat-eval: error: {e}", file=sys.stderr)
        return 2
    metrics = evaluate_panoptic(ps, pi, gs, gi, classes, robust_threshold=args.robust_threshold)
    print(f"{args.export_dir}: {len(names)} frames, robust threshold {args.robust_threshold:g}")
    print(format_metric_table({args.export_dir.name or str(args.export_dir): metrics}, _TABLE_KEYS))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"export_dir": str(args.export_dir), "frames": len(names),
                                         "robust_threshold": args.robust_threshold,
                                         "metrics": metrics}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
