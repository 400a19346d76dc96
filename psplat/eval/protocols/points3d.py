"""3D metrics: the Gaussians' labels transferred to labelled ground-truth points, scored per point.

The rules of PanopticRecon++'s `eval/eval_semantic_3D.py` (yuxuan1206/PanopticRecon_plus, commit
506d599), re-stated:

- semantic mIoU / mAcc over the points whose GT label is evaluated, one pool of points (not per
  frame); a class counts when it has GT points; IoU = TP / (TP + FP + FN), Acc = TP / (TP + FN);
- instance coverage over the points whose GT label is evaluated and whose GT instance id is > 0:
  the IoU of every (predicted id, GT id) pair, predicted id 0 included; a Hungarian assignment
  maximising the summed IoU (scipy's linear_sum_assignment); mCov = the mean IoU of the assigned
  pairs, mWCov = their mean weighted by the GT instance's share of those points.  With fewer
  predicted ids than GT instances only the assigned GT instances count (the reference's rule).

Points get the label of the nearest Gaussian centre within `radius` (else void 0, instance 0).  GT
instance ids of non-thing labels are set to 0 first, as the reference's ground-truth preparation
(`eval/scannet_3d_gt.py`) does.  `labelled_points_from_frames` makes GT points for scenes that ship
no labelled 3D ground truth (the generator's rooms) from their depth and GT label maps.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from psplat.core.geometry import camera_to_world, pixel_rays

from .._counting import compact, pair_counts
from .label_map import LabelMap

KEYS = ("miou", "macc", "mcov", "mwcov")


def transfer_labels(points: np.ndarray, centres: np.ndarray, sem: np.ndarray, inst: np.ndarray,
                    radius: float) -> tuple[np.ndarray, np.ndarray]:
    """points [P, 3], Gaussian centres [G, 3] with labels sem, inst [G] -> (sem [P], inst [P]) of the
    nearest centre within radius; points with none get (0, 0)."""
    if radius <= 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    points, centres = np.asarray(points, np.float64), np.asarray(centres, np.float64)
    if centres.shape[0] == 0:
        return np.zeros(points.shape[0], np.int64), np.zeros(points.shape[0], np.int64)
    dist, idx = cKDTree(centres).query(points, k=1, distance_upper_bound=radius)
    hit = np.isfinite(dist)
    s = np.zeros(points.shape[0], np.int64)
    i = np.zeros(points.shape[0], np.int64)
    s[hit] = np.asarray(sem, np.int64)[idx[hit]]
    i[hit] = np.asarray(inst, np.int64)[idx[hit]]
    return s, i


def semantic_3d(gt_sem: np.ndarray, pred_sem: np.ndarray, evaluated: np.ndarray) -> dict:
    """Pooled per-point mIoU / mAcc over GT-evaluated points, classes with GT points only."""
    mask = np.isin(gt_sem, evaluated)
    g, p = gt_sem[mask], pred_sem[mask]
    iou, acc = {}, {}
    for c in evaluated.tolist():
        obj = g == c
        if not obj.any():
            continue
        hit = p == c
        tp = int((hit & obj).sum())
        iou[c] = tp / int((hit | obj).sum())
        acc[c] = tp / int(obj.sum())
    return {"miou": float(np.mean(list(iou.values()))) if iou else 0.0,
            "macc": float(np.mean(list(acc.values()))) if acc else 0.0, "iou": iou, "acc": acc}


def coverage_3d(gt_inst: np.ndarray, pred_inst: np.ndarray) -> dict:
    """Hungarian-matched mCov / mWCov of GT instances [N] by predicted ids [N] (already masked)."""
    if gt_inst.size == 0:
        return {"mcov": 0.0, "mwcov": 0.0, "pairs": []}
    g_ids, g_idx = compact(gt_inst)
    p_ids, p_idx = compact(pred_inst)
    g_area = np.bincount(g_idx, minlength=g_ids.size)
    p_area = np.bincount(p_idx, minlength=p_ids.size)
    ip, ig, inter = pair_counts(p_idx, p_ids.size, g_idx, g_ids.size)
    iou = np.zeros((p_ids.size, g_ids.size))
    iou[ip, ig] = inter / (p_area[ip] + g_area[ig] - inter)
    rows, cols = linear_sum_assignment(-iou)
    vals = iou[rows, cols]
    weights = g_area[cols] / gt_inst.size
    return {"mcov": float(vals.mean()), "mwcov": float(np.average(vals, weights=weights)),
            "pairs": [(int(p_ids[r]), int(g_ids[c]), float(v)) for r, c, v in zip(rows, cols, vals)]}


def score_points(gt_sem, gt_inst, pred_sem, pred_inst, label_map: LabelMap) -> dict:
    """Per-point labels [P] (GT ids mapped through the label map; predictions in label space)
    -> {miou, macc, mcov, mwcov} and details."""
    gs = label_map.remap_gt(np.asarray(gt_sem, np.int64))
    gi = np.asarray(gt_inst, np.int64)
    ps, pi = np.asarray(pred_sem, np.int64), np.asarray(pred_inst, np.int64)
    evaluated = label_map.evaluated
    flags = label_map.thing_flags()
    things = np.array([c for c in evaluated.tolist() if flags.get(c) == 1], np.int64)
    gi = np.where(np.isin(gs, things), gi, 0)
    sem = semantic_3d(gs, ps, evaluated)
    m = np.isin(gs, evaluated) & (gi > 0)
    cov = coverage_3d(gi[m], pi[m])
    return {"miou": sem["miou"], "macc": sem["macc"], "mcov": cov["mcov"], "mwcov": cov["mwcov"],
            "semantic": sem, "pairs": cov["pairs"]}


def labelled_points_from_frames(scene, frame_ids, stride: int = 2, voxel: float | None = 0.02
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GT points [P, 3] with labels (sem [P], inst [P]) back-projected from the frames' depth and GT
    label maps (at the scene's size), every stride-th pixel; with `voxel`, one point per voxel of that
    edge (metres; the first seen), so often-seen surfaces do not outweigh the rest."""
    ids = list(frame_ids)
    gt_sem, gt_inst = scene.load_ground_truth(ids)
    pts, sems, insts = [], [], []
    for k, i in enumerate(ids):
        depth = torch.as_tensor(scene.depths[i])[::stride, ::stride]
        rays = pixel_rays(scene.height, scene.width, scene.K[i], stride)
        valid = depth > 0
        pts.append(camera_to_world(rays[valid] * depth[valid, None], scene.c2w[i]).numpy())
        sems.append(gt_sem[k, ::stride, ::stride][valid].numpy())
        insts.append(gt_inst[k, ::stride, ::stride][valid].numpy())
    p, s, n = np.concatenate(pts), np.concatenate(sems).astype(np.int64), np.concatenate(insts).astype(np.int64)
    if voxel:
        cells = np.floor(p / voxel).astype(np.int64)
        _, first = np.unique(cells, axis=0, return_index=True)
        p, s, n = p[first], s[first], n[first]
    return p.astype(np.float64), s, n


def points3d_metrics(points, gt_sem, gt_inst, centres, gauss_sem, gauss_inst, classes, radius: float = 0.05,
                     split: str = "test", label_map: LabelMap | None = None) -> dict[str, float]:
    """The training job's hook: GT points and the Gaussians' centres and labels -> {"<split>/3d/<key>"}."""
    lm = label_map if label_map is not None else LabelMap.from_classes(classes)
    ps, pi = transfer_labels(points, centres, gauss_sem, gauss_inst, radius)
    m = score_points(gt_sem, gt_inst, ps, pi, lm)
    return {f"{split}/3d/{k}": float(m[k]) for k in KEYS}
