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

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from psplat.core.geometry import camera_to_world, pixel_rays
from psplat.core.ply import read_gaussian_ply
from psplat.data.classes import ClassTable
from psplat.data.scene_reader import load_scene

from .._counting import compact, pair_counts
from ..table import format_metric_table
from .label_map import LabelMap, LabelRow

KEYS = ("miou", "macc", "mcov", "mwcov")
#: metres; on the default room 99 % of the GT points have a Gaussian this close (0.05 m: 88 %)
DEFAULT_RADIUS = 0.1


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


def points3d_metrics(points, gt_sem, gt_inst, centres, gauss_sem, gauss_inst, classes, radius: float = DEFAULT_RADIUS,
                     split: str = "test", label_map: LabelMap | None = None) -> dict[str, float]:
    """The training job's hook: GT points and the Gaussians' centres and labels -> {"<split>/3d/<key>"},
    plus `<split>/3d/labelled`, the share of GT points given a non-void label (the radius shows there)."""
    lm = label_map if label_map is not None else LabelMap.from_classes(classes)
    ps, pi = transfer_labels(points, centres, gauss_sem, gauss_inst, radius)
    m = score_points(gt_sem, gt_inst, ps, pi, lm)
    out = {f"{split}/3d/{k}": float(m[k]) for k in KEYS}
    out[f"{split}/3d/labelled"] = float((ps > 0).mean()) if ps.size else 0.0
    return out


# ----------------------------------------------------------------------------------------------
# ground truth on disk
# ----------------------------------------------------------------------------------------------

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def read_ply_vertices(path) -> dict[str, np.ndarray]:
    """The vertex properties of a binary little-endian PLY whose first element is `vertex` (ScanNet's
    meshes), by name."""
    path = Path(path)
    raw = path.read_bytes()
    marker = b"end_header\n"
    if not raw.startswith(b"ply") or marker not in raw:
        raise ValueError(f"{path}: not a PLY file")
    end = raw.index(marker) + len(marker)
    lines = raw[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise ValueError(f"{path}: only binary little-endian PLY is read, header says "
                         f"{next((l for l in lines if l.startswith('format')), '?')!r}")
    elements = [l.split() for l in lines if l.startswith("element")]
    if not elements or elements[0][1] != "vertex":
        raise ValueError(f"{path}: the first element must be 'vertex'")
    n, fields, in_vertex = int(elements[0][2]), [], False
    for l in lines:
        t = l.split()
        if t[:1] == ["element"]:
            in_vertex = t[1] == "vertex"
        elif t[:1] == ["property"] and in_vertex:
            if t[1] == "list" or t[1] not in _PLY_TYPES:
                raise ValueError(f"{path}: unsupported vertex property {l!r}")
            fields.append((t[2], "<" + _PLY_TYPES[t[1]]))
    table = np.frombuffer(raw, dtype=fields, count=n, offset=end)
    return {k: table[k].copy() for k, _ in fields}


def read_scannet_points(scan_dir, label_map: LabelMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ScanNet scan folder -> (points [P, 3], label [P], instance [P]) of its `_vh_clean_2` mesh
    vertices: labels from `_vh_clean_2.labels.ply` (NYU40 ids mapped through the label map's nyu40
    column), instances from `.aggregation.json` segment groups over `_vh_clean_2.0.010000.segs.json`
    (objectId + 1; vertices in no group are 0)."""
    d = Path(scan_dir)

    def one(pattern):
        found = sorted(d.glob(pattern))
        if len(found) != 1:
            raise FileNotFoundError(f"{d}: expected one {pattern}, found {[f.name for f in found]}")
        return found[0]

    verts = read_ply_vertices(one("*_vh_clean_2.labels.ply"))
    if "label" not in verts:
        raise ValueError(f"{one('*_vh_clean_2.labels.ply')}: no vertex property 'label'")
    points = np.stack([verts["x"], verts["y"], verts["z"]], 1).astype(np.float64)
    lut = label_map.nyu40_lookup()
    nyu = verts["label"].astype(np.int64)
    labels = np.where(nyu < lut.size, lut[np.minimum(nyu, lut.size - 1)], 0)
    seg_path = one("*_vh_clean_2.0.010000.segs.json")
    seg = np.asarray(json.loads(seg_path.read_text())["segIndices"], np.int64)
    if seg.size != points.shape[0]:
        raise ValueError(f"{seg_path}: {seg.size} segment indices for {points.shape[0]} vertices")
    seg_to_inst = {}
    for group in json.loads(one("*.aggregation.json").read_text())["segGroups"]:
        for s in group["segments"]:
            seg_to_inst[int(s)] = int(group["objectId"]) + 1
    inst = np.array([seg_to_inst.get(int(s), 0) for s in np.unique(seg)], np.int64)
    return points, labels, inst[np.searchsorted(np.unique(seg), seg)]


def main(argv=None) -> int:
    """python -m psplat.eval.protocols.points3d RUN/point_cloud.ply (--scannet SCAN_DIR | --scene SCENE_ROOT)"""
    ap = argparse.ArgumentParser(prog="psplat-eval-3d", description="3D metrics of a run's Gaussians "
                                 "(PanopticRecon++ eval_semantic_3D rules)")
    ap.add_argument("gaussians", type=Path, help="point_cloud.ply of a run (semantic_class, instance_query)")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--scannet", type=Path, help="ScanNet scan folder (_vh_clean_2 mesh, labels, segments)")
    src.add_argument("--scene", type=Path, help="a psplat scene folder: GT points from its depth and GT maps")
    ap.add_argument("--label-map", type=Path, help="label map CSV (with --scannet: needs its nyu40 column)")
    ap.add_argument("--classes", type=Path, help="classes.json (default: the scene's, or beside the PLY's "
                    "predictions/)")
    ap.add_argument("--radius", type=float, default=DEFAULT_RADIUS, help="label transfer radius in metres")
    ap.add_argument("--instance-property", default="instance_query",
                    help="the PLY's per-Gaussian instance ids: instance_query (the raw query, every Gaussian "
                         "has one, as the reference's argmax) or instance_id (the run's objects, 0 = stuff)")
    ap.add_argument("--json", type=Path, help="also write the metrics here")
    args = ap.parse_args(argv)
    try:
        g = read_gaussian_ply(args.gaussians)
        for k in ("semantic_class", args.instance_property):
            if k not in g:
                raise ValueError(f"{args.gaussians}: no per-Gaussian {k!r} (not a panoptic run's point_cloud.ply, "
                                 "or one written before it had it)")
        centres = np.stack([g["x"], g["y"], g["z"]], 1)
        if args.scene is not None:
            scene = load_scene(args.scene)
            classes = scene.classes
            points, gs, gi = labelled_points_from_frames(scene, range(scene.num_frames))
        else:
            classes = ClassTable.load(args.classes or args.gaussians.parent / "predictions" / "classes.json")
        lm = LabelMap.read(args.label_map) if args.label_map else LabelMap.from_classes(classes)
        if args.scannet is not None:
            points, gs, gi = read_scannet_points(args.scannet, lm)
            lm = LabelMap(tuple(LabelRow(r.label, r.nyu40, r.name, r.label, r.thing, r.evaluated)
                                for r in lm.rows), lm.source)  # the points already carry labels
        ps, pi = transfer_labels(points, centres, g["semantic_class"], g[args.instance_property], args.radius)
        m = score_points(gs, gi, ps, pi, lm)
    except (OSError, ValueError) as e:
        print(f"psplat-eval-3d: error: {e}", file=sys.stderr)
        return 2
    hit = float((ps > 0).mean()) if ps.size else 0.0
    print(f"{args.gaussians}: {centres.shape[0]} Gaussians, {points.shape[0]} GT points "
          f"({100 * hit:.1f}% given a non-void label within {args.radius:g} m)")
    print(format_metric_table({"3d": m}, KEYS))
    if args.json is not None:
        args.json.write_text(json.dumps({"radius": args.radius, "points": int(points.shape[0]),
                                         "metrics": {k: m[k] for k in KEYS}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
