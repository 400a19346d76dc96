"""Re-score a saved export without retraining, under one named protocol or all of them.

    python -m psplat.eval.cli EXPORT_DIR [--protocol psplat|panoptic_lifting|panopticrecon|all]
        [--variant scannet|scannetpp] [--label-map map.csv] [--size auto|reference|none|WxH]
        [--robust-threshold T] [--json out.json]

The protocols' rules side by side: docs/metrics.md.  panopticrecon reads the scene's label map CSV
(`idx,nyu40,class,label,thing,evaluated`): --label-map, else EXPORT_DIR/label_map.csv, else the identity
map of classes.json, which is then written to EXPORT_DIR/label_map.csv for editing (when writable).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .config import EvalConfig
from .export import read_export
from .protocols import KEYS, PROTOCOLS, LabelMap, panopticrecon, prefixed, score
from .table import format_metric_table

_TABLE_KEYS = ("pq", "sq", "rq", "pq_things", "pq_stuff", "miou", "macc", "mcov", "mwcov")
LABEL_MAP_NAME = "label_map.csv"


def _size(text: str):
    if text in panopticrecon.SIZE_MODES:
        return text
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size must be auto, reference, none or WIDTHxHEIGHT, got {text!r}")
    return w, h


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="psplat-eval", description=__doc__.strip().splitlines()[0])
    p.add_argument("export_dir", type=Path, help="folder written by psplat.eval.write_export")
    p.add_argument("--protocol", choices=PROTOCOLS + ("all",), default="psplat",
                   help="which rules to score with; all: one table, a row per protocol")
    p.add_argument("--robust-threshold", type=float, default=EvalConfig.robust_threshold,
                   help="psplat / panoptic_lifting: small-class threshold (0 keeps all)")
    p.add_argument("--variant", choices=sorted(panopticrecon.VARIANTS), default="scannet",
                   help="panopticrecon: scannet (TP IoU > 0.1) or scannetpp (> 0.3, GT ids > 10000 zeroed)")
    p.add_argument("--label-map", type=Path, default=None,
                   help=f"panopticrecon: label map CSV (default: EXPORT_DIR/{LABEL_MAP_NAME} or classes.json's)")
    p.add_argument("--size", type=_size, default="auto",
                   help="panopticrecon: frame size scored: auto (native/4 for frames at the variant's native "
                        "size, else as they are), reference (always native/4), none, or WxH")
    p.add_argument("--json", type=Path, default=None, help="also write the metrics here")
    return p


def _label_map(args, classes) -> tuple[LabelMap, str]:
    if args.label_map is not None:
        return LabelMap.read(args.label_map), str(args.label_map)
    path = args.export_dir / LABEL_MAP_NAME
    if path.is_file():
        return LabelMap.read(path), str(path)
    lm = LabelMap.from_classes(classes)
    try:
        lm.write(path)
        return lm, f"{path} (written from classes.json)"
    except OSError:  # a read-only export still scores, with the map kept in memory
        return lm, "classes.json (identity map; export folder not writable)"


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    chosen = PROTOCOLS if args.protocol == "all" else (args.protocol,)
    try:
        names, ps, pi, gs, gi, classes = read_export(args.export_dir)
        label_map, lm_source = _label_map(args, classes) if "panopticrecon" in chosen else (None, None)
        scores = {p: score(p, ps, pi, gs, gi, classes, robust_threshold=args.robust_threshold,
                           label_map=label_map, variant=args.variant, size=args.size) for p in chosen}
    except (OSError, ValueError) as e:
        # A broken export or label map is a user error: one readable line, not a traceback.
        print(f"psplat-eval: error: {e}", file=sys.stderr)
        return 2
    settings = {"robust_threshold": args.robust_threshold}
    print(f"{args.export_dir}: {len(names)} frames of {ps.shape[2]}x{ps.shape[1]}")
    if "psplat" in chosen or "panoptic_lifting" in chosen:
        print(f"  psplat / panoptic_lifting: robust threshold {args.robust_threshold:g}")
    if "panopticrecon" in chosen:
        v = panopticrecon.variant_of(args.variant)
        size = panopticrecon.scoring_size(v, (ps.shape[2], ps.shape[1]), args.size) or (ps.shape[2], ps.shape[1])
        settings.update(variant=v.name, tp_iou=v.tp_iou, size=list(size), label_map=lm_source)
        print(f"  panopticrecon: variant {v.name} (TP at IoU > {v.tp_iou:g}), scored at {size[0]}x{size[1]}, "
              f"label map {lm_source}")
    if len(chosen) == 1:
        keys = _TABLE_KEYS if chosen[0] == "psplat" else KEYS[chosen[0]]
        print(format_metric_table({f"{args.export_dir.name or args.export_dir} ({chosen[0]})": scores[chosen[0]]},
                                  keys))
    else:
        print(format_metric_table(scores, name_header="protocol"))
    if args.json is not None:
        flat = {}
        for p in chosen:
            flat.update(prefixed(p, scores[p], split=""))
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"export_dir": str(args.export_dir), "frames": len(names),
                                         "protocols": list(chosen), "settings": settings, "metrics": flat},
                                        indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
