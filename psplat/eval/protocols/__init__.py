"""Named scoring protocols: one set of predictions, scored under each published set of rules.

- `psplat`: the headline (`test/pq`, ...): Panoptic Lifting's PQ^scene with the ground-truth-only
  small-class filter, pooled mIoU/mAcc, mCov/mWCov (psplat/eval/metrics.py);
- `panoptic_lifting`: Panoptic Lifting's released rules: its class filter on prediction *or* ground
  truth (today's `_pl` keys) and its robust mIoU/mAcc; it reports no coverage;
- `panopticrecon`: PanopticRecon++'s (the paper's Table I), `panopticrecon.py`, with its ScanNet
  (TP IoU > 0.1) and ScanNet++ (> 0.3) variants and a label-map CSV (`label_map.py`).

The rules side by side: docs/metrics.md.  `score` gives a protocol's unprefixed keys; `prefixed`
puts them under their own prefix for metrics.json / the logger: psplat's are the headline
`<split>/<key>`, every other protocol's `<split>/<protocol>/<key>`.
"""

from __future__ import annotations

from typing import Mapping

from psplat.data.classes import ClassTable

from ..metrics import PQ_KEYS, evaluate_panoptic, panoptic_quality, semantic_metrics
from . import panopticrecon
from .label_map import LabelMap
from .panopticrecon import PanopticReconTally

PROTOCOLS = ("psplat", "panoptic_lifting", "panopticrecon")
#: the float keys each protocol reports
KEYS = {
    "psplat": PQ_KEYS + ("miou", "macc", "mcov", "mwcov"),
    "panoptic_lifting": ("pq", "sq", "rq", "pq_things", "pq_stuff", "miou", "macc"),
    "panopticrecon": panopticrecon.KEYS,
}


def check_protocol(name: str) -> str:
    if name not in PROTOCOLS:
        raise ValueError(f"unknown scoring protocol {name!r}: one of {', '.join(PROTOCOLS)}")
    return name


def score(protocol: str, pred_sem, pred_inst, gt_sem, gt_inst, classes: ClassTable, *,
          robust_threshold: float = 0.005, label_map: LabelMap | None = None,
          variant: str = "scannet", size="auto") -> dict[str, float]:
    """One protocol's metrics of stacked label maps [F, H, W] -> {key: float} (keys: KEYS[protocol]).

    robust_threshold: the small-class threshold of psplat and panoptic_lifting.
    label_map / variant / size: panopticrecon's inputs; label_map None = the identity map of `classes`.
    """
    check_protocol(protocol)
    if protocol == "psplat":
        m = evaluate_panoptic(pred_sem, pred_inst, gt_sem, gt_inst, classes, robust_threshold=robust_threshold)
        return {k: float(m[k]) for k in KEYS["psplat"]}
    if protocol == "panoptic_lifting":
        pq = panoptic_quality(pred_sem, pred_inst, gt_sem, gt_inst, classes.thing_ids, classes.stuff_ids,
                              robust_threshold, class_filter="pl")
        sem = semantic_metrics(pred_sem, gt_sem, classes.num_classes, robust=True,
                               robust_threshold=robust_threshold)
        return {"pq": pq["pq"], "sq": pq["sq"], "rq": pq["rq"], "pq_things": pq["pq_things"],
                "pq_stuff": pq["pq_stuff"], "miou": sem["miou"], "macc": sem["macc"]}
    lm = label_map if label_map is not None else LabelMap.from_classes(classes)
    m = panopticrecon.score(pred_sem, pred_inst, gt_sem, gt_inst, lm, variant, size)
    return {k: float(m[k]) for k in KEYS["panopticrecon"]}


def prefix(protocol: str, split: str = "test") -> str:
    """The prefix of a protocol's keys: `test/` for psplat, `test/<protocol>/` otherwise (split "" drops
    the split: `` and `<protocol>/`, the CLI's JSON)."""
    parts = ([split] if split else []) + ([] if check_protocol(protocol) == "psplat" else [protocol])
    return "/".join(parts) + "/" if parts else ""


def prefixed(protocol: str, metrics: Mapping[str, float], split: str = "test") -> dict[str, float]:
    pre = prefix(protocol, split)
    return {pre + k: float(v) for k, v in metrics.items()}


def unprefixed(protocol: str, metrics: Mapping[str, float], split: str = "test") -> dict[str, float]:
    """The inverse of `prefixed` on a metrics.json mapping: this protocol's keys, without the prefix."""
    pre = prefix(protocol, split)
    return {k[len(pre):]: v for k, v in metrics.items()
            if k.startswith(pre) and k[len(pre):] in KEYS[protocol]}


def panopticrecon_metrics(pred_sem, pred_inst, gt_sem, gt_inst, classes: ClassTable, split: str = "test",
                          variant: str = "scannet", label_map: LabelMap | None = None,
                          size="auto") -> dict[str, float]:
    """The training job's hook: stacked [F, H, W] int maps (numpy or torch) and the scene's ClassTable
    -> {"<split>/panopticrecon/<key>": float}, with the identity label map of `classes` by default."""
    return prefixed("panopticrecon", score("panopticrecon", pred_sem, pred_inst, gt_sem, gt_inst, classes,
                                           label_map=label_map, variant=variant, size=size), split)


__all__ = ["KEYS", "PROTOCOLS", "LabelMap", "PanopticReconTally", "check_protocol", "panopticrecon",
           "panopticrecon_metrics", "prefix", "prefixed", "score", "unprefixed"]
