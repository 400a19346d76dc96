"""An independent, deliberately plain re-statement of Panoptic Lifting's public scene-level PQ
(nihalsid/panoptic-lifting, util/panoptic_quality.py `panoptic_quality` with
dataset/preprocessing/preprocess_scannet.py `calculate_panoptic_quality_folders`), written from
reading it, to test psplat's `pq_pl` against.  Pixel-by-pixel Python dictionaries: slow, obvious.

Their steps: drop GT-void pixels; per class, the fraction of pixels it covers among the pixels
on each side; drop a class absent from both sides, or *present* on a side under the threshold;
stuff instance ids -> 0; pixels of dropped / unknown classes -> one void colour; segments are
(class, id) colours over all frames; a same-class pair with IoU > 0.5 (union without the void
overlaps) is a TP; unmatched GT not >50% under predicted void is FN; unmatched predictions not
>50% on GT void are FP; PQ/SQ/RQ per class, then the plain mean over the kept classes.
"""

from __future__ import annotations

from collections import Counter

import numpy as np


def pl_panoptic_quality(pred_sem, pred_inst, gt_sem, gt_inst, things, stuff, robust=0.005):
    ps, pi, gs, gi = (np.asarray(a).reshape(-1).tolist() for a in (pred_sem, pred_inst, gt_sem, gt_inst))
    keep = [k for k, g in enumerate(gs) if g != 0]
    ps, pi, gs, gi = ([a[k] for k in keep] for a in (ps, pi, gs, gi))
    n = len(gs)
    cp, cg = Counter(ps), Counter(gs)
    non_robust = {c for c, v in cp.items() if v / n < robust} | {c for c, v in cg.items() if v / n < robust}
    unused = (set(things) | set(stuff)) - (set(cp) | set(cg))
    things = set(things) - unused - non_robust
    stuff = set(stuff) - unused - non_robust
    void = (1 + max([0, *things, *stuff]), 0)

    def colours(sem, inst):
        out = []
        for s, i in zip(sem, inst):
            if s in stuff:
                out.append((s, 0))
            elif s in things:
                out.append((s, i))
            else:
                out.append(void)
        return out

    p, g = colours(ps, pi), colours(gs, gi)
    p_area, g_area, inter = Counter(p), Counter(g), Counter(zip(p, g))
    cats = sorted(things) + sorted(stuff)
    iou_sum = dict.fromkeys(cats, 0.0)
    tp, fp, fn = dict.fromkeys(cats, 0), dict.fromkeys(cats, 0), dict.fromkeys(cats, 0)
    p_matched, g_matched = set(), set()
    for (pc, gc), a in inter.items():
        if gc == void or pc[0] != gc[0]:
            continue
        union = p_area[pc] - inter.get((pc, void), 0) + g_area[gc] - inter.get((void, gc), 0) - a
        iou = a / union
        if iou > 0.5:
            p_matched.add(pc)
            g_matched.add(gc)
            iou_sum[gc[0]] += iou
            tp[gc[0]] += 1
    for gc in set(g_area) - g_matched - {void}:
        if inter.get((void, gc), 0) / g_area[gc] <= 0.5:
            fn[gc[0]] += 1
    for pc in set(p_area) - p_matched - {void}:
        if inter.get((pc, void), 0) / p_area[pc] <= 0.5:
            fp[pc[0]] += 1
    pq, sq, rq = [], [], []
    for c in cats:
        den = tp[c] + 0.5 * fp[c] + 0.5 * fn[c]
        pq.append(iou_sum[c] / den if den > 0 else 0.0)
        sq.append(iou_sum[c] / tp[c] if tp[c] > 0 else 0.0)
        rq.append(tp[c] / den if den > 0 else 0.0)
    mean = (lambda v: float(np.mean(v))) if cats else (lambda v: float("nan"))
    return {"pq": mean(pq), "sq": mean(sq), "rq": mean(rq), "classes": cats}
