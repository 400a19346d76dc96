"""Scene-level panoptic, semantic and instance-coverage metrics (definitions: docs/metrics.md).

All functions take label maps of identical shape — stacked test frames [F, H, W], one frame [H, W],
or already flat [N] — as numpy arrays or torch tensors of non-negative integers.  Frames are
concatenated into one pixel list, so a segment/instance is identified by its id over the *whole
scene*: an instance whose predicted id changes between frames is two segments.

Common convention: ground-truth pixels of semantic class 0 (void) are removed before anything else,
so predictions there are neither rewarded nor penalised.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from ..data.classes import ClassTable
from ._counting import compact, counts, labelled_pixels, pair_counts

PQ_KEYS = ("pq", "sq", "rq", "pq_things", "sq_things", "rq_things", "pq_stuff", "sq_stuff", "rq_stuff")
# The same PQ under Panoptic Lifting's class filter (prediction *or* GT), for published tables.
PL_KEYS = ("pq_pl", "sq_pl", "rq_pl")
METRIC_KEYS = PQ_KEYS + ("miou", "macc", "mcov", "mwcov") + PL_KEYS
CLASS_FILTERS = ("gt", "pl")


# ----------------------------------------------------------------------------------------------
# PQ^scene / SQ / RQ
# ----------------------------------------------------------------------------------------------

def _kept_classes(pred_sem: np.ndarray, gt_sem: np.ndarray, candidates: set[int],
                  threshold: float, class_filter: str = "gt", weights: np.ndarray | None = None) -> set[int]:
    """Classes PQ is averaged over (spec step 2).  Fractions are over the non-void GT pixels.

    class_filter="gt" (the headline): a candidate class is kept when it occurs in the prediction
    or the ground truth and covers at least `threshold` of the ground-truth pixels; a GT class the
    prediction misses stays and scores 0, so predicting one class everywhere cannot drop the rest.
    class_filter="pl": Panoptic Lifting's `get_non_robust_classes_for_image` rule: drop a class
    absent from both, and a class *present* in the prediction under `threshold` of its pixels or
    present in the GT under `threshold` (a class absent from one side is not dropped for it).
    threshold=0 keeps every class present in either, under both rules.
    weights: pixels each entry stands for (None = 1; see `SceneCounts`).
    """
    if class_filter not in CLASS_FILTERS:
        raise ValueError(f"class_filter must be one of {CLASS_FILTERS}, got {class_filter!r}")
    n = gt_sem.size if weights is None else int(weights.sum())
    if n == 0 or not candidates:
        return set()
    size = max(int(pred_sem.max()), int(gt_sem.max()), max(candidates)) + 1
    cp = counts(pred_sem, weights, size)
    cg = counts(gt_sem, weights, size)
    kept = set()
    for c in candidates:
        if cp[c] + cg[c] == 0:
            continue
        if class_filter == "gt":
            if cg[c] / n < threshold:
                continue
        elif (cp[c] > 0 and cp[c] / n < threshold) or (cg[c] > 0 and cg[c] / n < threshold):
            continue
        kept.add(c)
    return kept


def _segments(sem: np.ndarray, inst: np.ndarray, things: set[int], stuff: set[int],
              weights: np.ndarray | None = None):
    """Assign every pixel a scene-level segment (spec step 3).

    sem, inst: [N].  Thing pixels -> segment (class, inst); stuff pixels -> (class, 0), one segment
    per class; any other class (incl. void and filtered classes) -> the void segment, index 0.
    Returns (seg_index [N] in 0..S-1, seg_class [S], seg_area [S]); seg_class[0] = -1 for void.
    """
    size = max(int(sem.max()) if sem.size else 0, max(things | stuff, default=0)) + 1
    thing_lut = np.zeros(size, bool)
    stuff_lut = np.zeros(size, bool)
    thing_lut[list(things)] = True
    stuff_lut[list(stuff)] = True
    is_thing = thing_lut[sem]
    valid = is_thing | stuff_lut[sem]
    # Compact instance ids first so that the (class, inst) key range stays small enough to tabulate.
    _, inst_c = compact(np.where(is_thing, inst, 0))
    n_inst = int(inst_c.max()) + 1 if inst_c.size else 1
    # In-place arithmetic: at ScanNet size each [N] temporary is ~250 MB of memory traffic.
    key = sem * n_inst
    key += inst_c
    key += 1
    key[~valid] = 0
    seg_keys, seg_index = compact(key)
    if seg_keys.size == 0 or seg_keys[0] != 0:  # no void pixel: still reserve index 0 for void
        seg_keys = np.concatenate([[0], seg_keys])
        seg_index = seg_index + 1
    seg_class = np.where(seg_keys == 0, -1, (seg_keys - 1) // n_inst)
    seg_area = counts(seg_index, weights, seg_keys.size)
    return seg_index, seg_class, seg_area


def _labelled(weights, **maps) -> list:
    """labelled_pixels of the maps, plus the weights kept with them (None stays None)."""
    if weights is None:
        return [*labelled_pixels(**maps), None]
    return labelled_pixels(**maps, weights=weights)


def _ratio(num, den):
    """Elementwise num/den with 0 where den == 0 (the spec's convention for empty denominators)."""
    num = np.asarray(num, float)
    den = np.asarray(den, float)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def panoptic_quality(pred_sem, pred_inst, gt_sem, gt_inst, thing_ids: Iterable[int],
                     stuff_ids: Iterable[int], robust_threshold: float = 0.005,
                     class_filter: str = "gt", weights=None) -> dict:
    """Scene-level panoptic quality (Panoptic Lifting's PQ^scene).

    pred_sem, pred_inst, gt_sem, gt_inst: [F, H, W] (or any identical shape) integer maps.
    thing_ids / stuff_ids: class ids (void 0 must be in neither).
    class_filter: "gt" (headline: drop classes under `robust_threshold` of the GT pixels) or "pl"
    (Panoptic Lifting's public rule, prediction or GT); see `_kept_classes`.
    weights: same shape, the pixels each entry stands for (None = each entry is one pixel): the
    scene as a table of distinct label combinations (`SceneCounts`) scores like its pixels.

    IoU of same-class segments P, G:
        |P∩G| / (|P| - |P∩GTvoid| + |G| - |Pvoid∩G| - |P∩G|),  TP iff IoU > 0.5,
    where void is class 0 in the prediction or any class not kept by the filter.  Unmatched GT
    segments >50% covered by predicted void are not FN; unmatched predicted segments >50% on GT void
    are not FP.  A thing pixel with instance id 0 is the segment (class, 0) like any other id.

    Returns {pq, sq, rq, pq_things, sq_things, rq_things, pq_stuff, sq_stuff, rq_stuff} as floats
    (unweighted means over kept classes; 0.0 for an empty group), plus
    "per_class": {class_id: {pq, sq, rq, tp, fp, fn, iou_sum, thing}},
    "things" / "stuff": the kept class ids of each kind.
    """
    things, stuff = {int(c) for c in thing_ids}, {int(c) for c in stuff_ids}
    if things & stuff or 0 in things | stuff:
        raise ValueError(f"thing and stuff ids must be disjoint and exclude void 0: "
                         f"things={sorted(things)} stuff={sorted(stuff)}")
    ps, pi, gs, gi, w = _labelled(weights, pred_sem=pred_sem, pred_inst=pred_inst, gt_sem=gt_sem,
                                  gt_inst=gt_inst)

    kept = _kept_classes(ps, gs, things | stuff, robust_threshold, class_filter, w)
    k_things, k_stuff = things & kept, stuff & kept
    p_idx, p_cls, p_area = _segments(ps, pi, k_things, k_stuff, w)
    g_idx, g_cls, g_area = _segments(gs, gi, k_things, k_stuff, w)

    ip, ig, inter = pair_counts(p_idx, p_cls.size, g_idx, g_cls.size, w)
    # Overlap of each segment with the other side's void (index 0 on both sides).
    p_on_void = np.zeros(p_cls.size, np.int64)
    g_on_void = np.zeros(g_cls.size, np.int64)
    p_on_void[ip[ig == 0]] = inter[ig == 0]
    g_on_void[ig[ip == 0]] = inter[ip == 0]

    cand = (ip > 0) & (ig > 0) & (p_cls[ip] == g_cls[ig])
    ip, ig, inter = ip[cand], ig[cand], inter[cand]
    union = p_area[ip] - p_on_void[ip] + g_area[ig] - g_on_void[ig] - inter
    iou = inter / union
    match = iou > 0.5  # >0.5 makes matches one-to-one, so no assignment problem to solve

    n_cls = max(kept, default=0) + 1
    tp = np.bincount(g_cls[ig[match]], minlength=n_cls)
    iou_sum = np.bincount(g_cls[ig[match]], weights=iou[match], minlength=n_cls)
    p_matched = np.zeros(p_cls.size, bool)
    g_matched = np.zeros(g_cls.size, bool)
    p_matched[ip[match]] = True
    g_matched[ig[match]] = True
    # Index 0 is void, never a segment; the >50% void exceptions use strict inequality as specified.
    is_fn = ~g_matched & (2 * g_on_void <= g_area)
    is_fp = ~p_matched & (2 * p_on_void <= p_area)
    is_fn[0] = is_fp[0] = False
    fn = np.bincount(g_cls[is_fn], minlength=n_cls)
    fp = np.bincount(p_cls[is_fp], minlength=n_cls)

    den = tp + 0.5 * fp + 0.5 * fn
    pq_c, sq_c, rq_c = _ratio(iou_sum, den), _ratio(iou_sum, tp), _ratio(tp, den)
    per_class = {c: {"pq": float(pq_c[c]), "sq": float(sq_c[c]), "rq": float(rq_c[c]),
                     "tp": int(tp[c]), "fp": int(fp[c]), "fn": int(fn[c]),
                     "iou_sum": float(iou_sum[c]), "thing": c in things}
                 for c in sorted(kept)}

    out: dict = {}
    for suffix, group in (("", kept), ("_things", k_things), ("_stuff", k_stuff)):
        for m in ("pq", "sq", "rq"):
            vals = [per_class[c][m] for c in group]
            out[m + suffix] = float(np.mean(vals)) if vals else 0.0
    out["per_class"] = per_class
    out["things"], out["stuff"] = sorted(k_things), sorted(k_stuff)
    return out


# ----------------------------------------------------------------------------------------------
# mIoU / mAcc
# ----------------------------------------------------------------------------------------------

def semantic_metrics(pred_sem, gt_sem, num_classes: int, robust: bool = False,
                     robust_threshold: float = 0.005, weights=None) -> dict:
    """Mean IoU and mean class accuracy from one confusion matrix over all pixels.

    pred_sem, gt_sem: [F, H, W] (or identical shapes) with ids in 0..num_classes-1 (num_classes
    includes void 0).  GT-void pixels are removed; a *predicted* void on a labelled pixel is a miss
    (FN) of the GT class.  Classes 1..num_classes-1 with neither GT nor predicted pixels are skipped;
    with `robust`, classes under `robust_threshold` of the pixels in both GT and prediction are too.
    Accuracy TP/(TP+FN) is undefined for a class without GT pixels, so such a class (present only in
    the prediction) counts in mIoU (IoU 0) but not in mAcc.  weights: as in `panoptic_quality`.

    Returns {miou, macc, iou: {c: float}, acc: {c: float}, classes: [evaluated ids],
    confusion: int64 [num_classes, num_classes] (rows GT, columns prediction)}.
    """
    ps, gs, w = _labelled(weights, pred_sem=pred_sem, gt_sem=gt_sem)
    k = int(num_classes)
    for name, v in (("pred_sem", ps), ("gt_sem", gs)):
        if v.size and v.max() >= k:
            raise ValueError(f"{name} has class id {int(v.max())} >= num_classes={k}")
    conf = counts(gs * k + ps, w, k * k).reshape(k, k)
    tp = np.diag(conf)
    n_gt, n_pred = conf.sum(1), conf.sum(0)
    n = max(gs.size if w is None else int(w.sum()), 1)

    classes = [c for c in range(1, k) if n_gt[c] + n_pred[c] > 0]
    if robust:
        classes = [c for c in classes
                   if not (n_gt[c] / n < robust_threshold and n_pred[c] / n < robust_threshold)]
    iou = {c: float(tp[c] / (n_gt[c] + n_pred[c] - tp[c])) for c in classes}
    acc = {c: float(tp[c] / n_gt[c]) for c in classes if n_gt[c] > 0}
    return {"miou": float(np.mean(list(iou.values()))) if iou else 0.0,
            "macc": float(np.mean(list(acc.values()))) if acc else 0.0,
            "iou": iou, "acc": acc, "classes": classes, "confusion": conf}


# ----------------------------------------------------------------------------------------------
# mCov / mWCov
# ----------------------------------------------------------------------------------------------

def instance_coverage(pred_inst, gt_sem, gt_inst, thing_ids: Iterable[int], weights=None) -> dict:
    """Instance coverage of GT thing instances by predicted instances.

    pred_inst, gt_sem, gt_inst: [F, H, W] (or identical shapes).
    Predicted instances are keyed by the raw predicted id alone (psplat ids are global, class-agnostic
    query ids); id 0 means "no instance" and is never a match.  A GT instance is a gt_inst id != 0 over
    the GT-thing pixels (ids are consistent across frames in GT).  After removing GT-void pixels,
    for each GT instance g: cov_g = IoU(g, p*) with p* the predicted id of largest overlap
    (smallest id on ties), |p*| counted over all remaining pixels (so spill onto stuff costs), and
    cov_g = 0 if no nonzero id overlaps g.

    Returns {mcov: mean_g cov_g, mwcov: Σ_g |g|/Σ|g'| · cov_g, coverage: {gt_id: cov_g}}
    (0.0 when there are no GT thing instances).  weights: as in `panoptic_quality`.
    """
    pi, gs, gi, w = _labelled(weights, pred_inst=pred_inst, gt_sem=gt_sem, gt_inst=gt_inst)
    things = sorted({int(c) for c in thing_ids})
    thing_lut = np.zeros(max(things + [int(gs.max()) if gs.size else 0]) + 1, bool)
    thing_lut[things] = True  # a lookup table is linear-time, unlike np.isin's sort
    on_thing = thing_lut[gs] & (gi != 0)

    g_ids, g_idx = compact(gi[on_thing])
    if g_ids.size == 0:
        return {"mcov": 0.0, "mwcov": 0.0, "coverage": {}}
    w_thing = None if w is None else w[on_thing]
    p_ids, p_idx_all = compact(pi)
    p_area = counts(p_idx_all, w, p_ids.size)
    g_area = counts(g_idx, w_thing, g_ids.size)

    p_idx = p_idx_all[on_thing]
    nz = p_ids[p_idx] != 0
    ig, ip, inter = pair_counts(g_idx[nz], g_ids.size, p_idx[nz], p_ids.size,
                                None if w_thing is None else w_thing[nz])
    # Best match per GT instance: sort by (instance, -overlap, pred id), take each group's first row.
    order = np.lexsort((ip, -inter, ig))
    ig, ip, inter = ig[order], ip[order], inter[order]
    first = np.r_[True, ig[1:] != ig[:-1]][: ig.size]  # [: size] handles no overlap at all
    ig, ip, inter = ig[first], ip[first], inter[first]

    cov = np.zeros(g_ids.size)
    cov[ig] = inter / (g_area[ig] + p_area[ip] - inter)
    return {"mcov": float(cov.mean()),
            "mwcov": float((g_area * cov).sum() / g_area.sum()),
            "coverage": {int(g): float(c) for g, c in zip(g_ids, cov)}}


# ----------------------------------------------------------------------------------------------
# Everything at once
# ----------------------------------------------------------------------------------------------

def evaluate_panoptic(pred_sem, pred_inst, gt_sem, gt_inst, classes: ClassTable,
                      robust_threshold: float = 0.005, weights=None) -> dict[str, float]:
    """All scene metrics as flat floats in [0, 1].

    Keys: pq, sq, rq, pq_things, sq_things, rq_things, pq_stuff, sq_stuff, rq_stuff, miou, macc,
    mcov, mwcov, pq_pl, sq_pl, rq_pl.  mIoU/mAcc use the default (non-robust) class set; PQ uses
    `robust_threshold` with the GT-only class filter, the `_pl` keys Panoptic Lifting's filter.
    weights: as in `panoptic_quality` (a scene added frame by frame: `SceneCounts.evaluate`).
    """
    # Convert and drop GT void once: the three metrics below then work on these arrays copy-free.
    pred_sem, pred_inst, gt_sem, gt_inst, w = _labelled(
        weights, pred_sem=pred_sem, pred_inst=pred_inst, gt_sem=gt_sem, gt_inst=gt_inst)
    pq = panoptic_quality(pred_sem, pred_inst, gt_sem, gt_inst, classes.thing_ids,
                          classes.stuff_ids, robust_threshold, weights=w)
    sem = semantic_metrics(pred_sem, gt_sem, classes.num_classes, weights=w)
    cov = instance_coverage(pred_inst, gt_sem, gt_inst, classes.thing_ids, weights=w)
    # Both filters usually keep the same classes (a good render): then the numbers are the same.
    pl_kept = _kept_classes(pred_sem, gt_sem, set(classes.thing_ids) | set(classes.stuff_ids),
                            robust_threshold, "pl", w)
    pl = pq if pl_kept == set(pq["things"]) | set(pq["stuff"]) else panoptic_quality(
        pred_sem, pred_inst, gt_sem, gt_inst, classes.thing_ids, classes.stuff_ids, robust_threshold,
        class_filter="pl", weights=w)
    out = {k: pq[k] for k in PQ_KEYS}
    out.update({f"{m}_pl": pl[m] for m in ("pq", "sq", "rq")})
    out.update(miou=sem["miou"], macc=sem["macc"], mcov=cov["mcov"], mwcov=cov["mwcov"])
    return out
