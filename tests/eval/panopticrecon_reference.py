"""A literal, loop-by-loop re-statement of PanopticRecon++'s evaluation rules, for tests only.

Written from reading `eval/eval_segmentation_scannet.py` / `_scannetpp.py` (yuxuan1206/PanopticRecon_plus,
commit 506d599), following its order of operations step by step: per-frame PIL resize, ground truth
remapped through the label map's rows, per-frame semantic loop, in-place instance relabelling
(void pixels first, then each original id in sorted order), segment dictionaries built by majority
vote, then a loop over every (GT id, predicted id) pair.  It shares no code with
psplat/eval/protocols/panopticrecon.py, so the vectorised version is checked against it.

rows: [(idx, label, thing, evaluated), ...] like the CSV; frames are [H, W] int numpy arrays.
"""

from __future__ import annotations

import numpy as np
from PIL import Image


def _resize(m, size):
    if size is None:
        return m.astype(np.int64)
    return np.array(Image.fromarray(m.astype(np.int32)).resize(size, Image.NEAREST)).astype(np.int64)


def _relabel(instances, semantics, evaluated, thing_of):
    """Void pixels of an evaluated class -> a new id per class; each original id takes its majority
    class: not evaluated -> 0, stuff -> merged into the first id of that class, thing -> listed."""
    instances = instances.copy()
    stuff_first = {}
    things = []
    original_ids = np.unique(instances)
    next_id = original_ids.max() + 1
    void = instances == 0
    if void.sum() != 0:
        for s in np.unique(semantics[void]):
            if s in evaluated:
                instances[void & (semantics == s)] = next_id
                next_id += 1
    for i in original_ids:
        if i == 0:
            continue
        vals, cnts = np.unique(semantics[instances == i], return_counts=True)
        s = vals[np.argmax(cnts)]
        if s not in evaluated:
            instances[instances == i] = 0
        elif thing_of[s] == 0:
            if s not in stuff_first:
                stuff_first[s] = i
            else:
                instances[instances == i] = stuff_first[s]
        elif thing_of[s] == 1:
            things.append(i)
    return instances, things


def _segment_table(semantics, instances):
    table = {}
    ids, areas = np.unique(instances, return_counts=True)
    for i, a in zip(ids, areas):
        if i == 0:
            continue
        vals, cnts = np.unique(semantics[instances == i], return_counts=True)
        table[i] = {"area": a, "cls": vals[np.argmax(cnts)]}
    return table


def evaluate(pred_sem, pred_inst, gt_sem, gt_inst, rows, tp_iou=0.1, size=None, max_gt_instance=None):
    """Frames as lists/stacks of [H, W]; returns {pq, sq, rq, miou, macc, mcov, mwcov, match_iou}."""
    lut = np.zeros(max(r[0] for r in rows) + 1, dtype=int)
    thing_of = {}
    for idx, label, thing, _ in rows:
        lut[idx] = label
        thing_of[label] = thing
    evaluated = np.unique([r[1] for r in rows if r[3] == 1])

    P_s, P_i, G_s, G_i = [], [], [], []
    for ps, pi, gs, gi in zip(pred_sem, pred_inst, gt_sem, gt_inst):
        ps, pi, gs, gi = (_resize(np.asarray(m), size) for m in (ps, pi, gs, gi))
        if max_gt_instance is not None:
            gi[gi > max_gt_instance] = 0
        gs = np.array([[lut[v] if v < lut.size else 0 for v in row] for row in gs])
        P_s.append(ps), P_i.append(pi), G_s.append(gs), G_i.append(gi)
    P_s, P_i, G_s, G_i = (np.stack(x) for x in (P_s, P_i, G_s, G_i))

    # semantic: per frame, per evaluated class of that frame's GT
    iou_sum, acc_sum, n_frames = {}, {}, {}
    for gs, ps in zip(G_s, P_s):
        mask = np.isin(gs, evaluated)
        for c in np.unique(gs):
            if c not in evaluated:
                continue
            obj = gs[mask] == c
            hit = ps[mask] == c
            tp = np.sum(hit & obj)
            fp = np.sum(hit & ~obj)
            fn = np.sum(~hit & obj)
            iou_sum[c] = iou_sum.get(c, 0.0) + tp / (tp + fp + fn)
            acc_sum[c] = acc_sum.get(c, 0.0) + tp / (tp + fn)
            n_frames[c] = n_frames.get(c, 0) + 1
    miou = sum(iou_sum[c] / n_frames[c] if c in n_frames else 0.0 for c in evaluated) / len(evaluated)
    macc = sum(acc_sum[c] / n_frames[c] if c in n_frames else 0.0 for c in evaluated) / len(evaluated)

    # GT relabelling, then coverage with the raw predicted ids
    G_i, gt_things = _relabel(G_i, G_s, evaluated, thing_of)
    covs, areas = [], []
    gt_ids, gt_areas = np.unique(G_i, return_counts=True)
    for gid, garea in zip(gt_ids, gt_areas):
        if gid not in gt_things:
            continue
        gmask = G_i == gid
        pids, inter = np.unique(P_i[gmask & (P_i > 0)], return_counts=True)
        if len(inter) == 0:
            covs.append(0.0)
        else:
            k = np.argmax(inter)
            covs.append(inter[k] / (np.sum(P_i == pids[k]) + np.sum(gmask) - inter[k]))
        areas.append(garea)
    covs, areas = np.array(covs, float), np.array(areas, float)
    mcov = float(covs.mean()) if covs.size else 0.0
    mwcov = float(np.sum(areas / areas.sum() * covs)) if covs.size else 0.0

    # prediction relabelling, segments, pair loop
    P_i, _ = _relabel(P_i, P_s, evaluated, thing_of)
    gt_seg = _segment_table(G_s, G_i)
    pr_seg = _segment_table(P_s, P_i)
    pairs = {}
    for g, p in zip(G_i.reshape(-1), P_i.reshape(-1)):
        pairs[(g, p)] = pairs.get((g, p), 0) + 1
    stat = {c: {"tp": 0, "fp": 0, "fn": 0, "iou": 0.0} for c in evaluated}
    g_done, p_done = set(), set()
    ious = []
    for (g, p), inter in pairs.items():
        if g not in gt_seg or p not in pr_seg or gt_seg[g]["cls"] != pr_seg[p]["cls"]:
            continue
        union = pr_seg[p]["area"] + gt_seg[g]["area"] - inter - pairs.get((0, p), 0)
        iou = inter / union
        if iou > tp_iou:
            stat[gt_seg[g]["cls"]]["tp"] += 1
            stat[gt_seg[g]["cls"]]["iou"] += iou
            ious.append(iou)
            g_done.add(g)
            p_done.add(p)
    for g, info in gt_seg.items():
        if g not in g_done:
            stat[info["cls"]]["fn"] += 1
    for p, info in pr_seg.items():
        if p not in p_done and not pairs.get((0, p), 0) / info["area"] > 0.5:
            stat[info["cls"]]["fp"] += 1
    pq = sq = rq = 0.0
    for c in evaluated:
        s = stat[c]
        if s["tp"] + s["fp"] + s["fn"] == 0:
            continue
        den = s["tp"] + 0.5 * s["fp"] + 0.5 * s["fn"]
        pq += s["iou"] / den
        sq += s["iou"] / s["tp"] if s["tp"] else 0.0
        rq += s["tp"] / den
    n = len(evaluated)
    return {"pq": pq / n, "sq": sq / n, "rq": rq / n, "miou": miou, "macc": macc, "mcov": mcov, "mwcov": mwcov,
            "match_iou": float(np.mean(ious)) if ious else 0.0}
