"""3D metrics (psplat/eval/protocols/points3d.py): label transfer, per-point semantics and
Hungarian-matched coverage, by hand-worked cases and against brute force over all assignments."""

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from psplat.data.classes import ClassInfo, ClassTable
from psplat.eval.protocols import LabelMap
from psplat.eval.protocols import points3d as p3
from psplat.eval.protocols.label_map import LabelRow

CLASSES = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "wall", False), ClassInfo(2, "chair", True)))


def test_transfer_takes_the_nearest_centre_within_the_radius():
    centres = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    points = np.array([[0.1, 0, 0], [0.6, 0, 0], [1.05, 0, 0], [3.0, 0, 0]])
    sem, inst = p3.transfer_labels(points, centres, np.array([1, 2]), np.array([5, 9]), radius=0.5)
    # 0.1 from centre 0; 0.4 from centre 1 (0.6 from 0); 0.05 from 1; 2.0 from both -> none
    assert sem.tolist() == [1, 2, 2, 0] and inst.tolist() == [5, 9, 9, 0]
    with pytest.raises(ValueError, match="radius"):
        p3.transfer_labels(points, centres, np.array([1, 2]), np.array([5, 9]), radius=0)


def test_semantics_pooled_over_evaluated_points():
    ev = np.array([1, 2])
    # GT: wall 6, chair 4, void 2.  Prediction: wall on 5 wall pts + 1 chair pt + both void pts;
    # chair on 1 wall pt + 3 chair pts.
    gt = np.array([1] * 6 + [2] * 4 + [0] * 2)
    pr = np.array([1] * 5 + [2] + [1] + [2] * 3 + [1, 1])
    m = p3.semantic_3d(gt, pr, ev)
    # void points are out: wall TP 5, FP 1, FN 1 -> 5/7; chair TP 3, FP 1, FN 1 -> 3/5.
    assert m["iou"] == pytest.approx({1: 5 / 7, 2: 3 / 5}) and m["acc"] == pytest.approx({1: 5 / 6, 2: 3 / 4})
    # a class without GT points is not in the mean
    assert p3.semantic_3d(np.array([1, 1]), np.array([2, 2]), ev)["iou"] == {1: 0.0}


def test_coverage_is_hungarian_and_counts_predicted_id_0():
    # GT A (id 1) 6 pts, B (id 2) 4 pts.  Pred id 7 on all of A and 2 of B; id 0 on the other 2 of B.
    gt = np.array([1] * 6 + [2] * 4)
    pr = np.array([7] * 8 + [0] * 2)
    m = p3.coverage_3d(gt, pr)
    # IoU(7, A) = 6/8, IoU(7, B) = 2/10, IoU(0, B) = 2/4, IoU(0, A) = 0: assignment {7: A, 0: B}.
    assert sorted(m["pairs"]) == [(0, 2, 0.5), (7, 1, 0.75)]
    assert m["mcov"] == pytest.approx(0.625) and m["mwcov"] == pytest.approx(0.75 * 0.6 + 0.5 * 0.4)
    # one predicted id for two GT instances: only the assigned one counts (the reference's rule)
    m = p3.coverage_3d(gt, np.full(10, 7))
    assert m["pairs"] == [(7, 1, 0.6)] and m["mcov"] == pytest.approx(0.6) and m["mwcov"] == pytest.approx(0.6)


def test_coverage_equals_brute_force_over_assignments():
    rng = np.random.default_rng(0)
    for _ in range(40):
        n = int(rng.integers(5, 40))
        gt = rng.integers(1, rng.integers(2, 5), n)
        pr = rng.integers(0, rng.integers(1, 5), n)
        m = p3.coverage_3d(gt, pr)
        g_ids, p_ids = np.unique(gt), np.unique(pr)
        iou = np.array([[((pr == p) & (gt == g)).sum() / ((pr == p) | (gt == g)).sum() for g in g_ids] for p in p_ids])
        k = min(len(p_ids), len(g_ids))
        # every one-to-one assignment of k predicted ids to k GT instances
        best = max(sum(iou[r, c] for r, c in zip(rows, cols))
                   for rows in itertools.permutations(range(len(p_ids)), k)
                   for cols in itertools.combinations(range(len(g_ids)), k))
        assert m["mcov"] * k == pytest.approx(best)


def test_score_points_masks_void_and_stuff_instances():
    lm = LabelMap.from_classes(CLASSES)
    # wall points carry instance id 4 in the GT (a stuff instance): not scored for coverage.
    gs = np.array([1, 1, 2, 2, 0])
    gi = np.array([4, 4, 1, 1, 9])
    ps = np.array([1, 1, 2, 2, 2])
    pi = np.array([0, 0, 3, 3, 3])
    m = p3.score_points(gs, gi, ps, pi, lm)
    # semantics: wall 1, chair 1 (the void point is out); coverage: chair vs id 3 -> 1 (void point out)
    assert (m["miou"], m["macc"], m["mcov"], m["mwcov"]) == pytest.approx((1, 1, 1, 1)) and m["pairs"] == [(3, 1, 1.0)]


def test_labelled_points_from_frames_back_projects_and_dedupes():
    # One 4x2 frame, identity pose, depth 2 m everywhere, f = 1 with centres at +0.5.
    K = torch.tensor([[1.0, 0, 2.0], [0, 1.0, 1.0], [0, 0, 1]])
    gt_sem = torch.tensor([[[1, 1, 2, 2], [1, 1, 2, 2]]])
    gt_inst = torch.tensor([[[0, 0, 5, 5], [0, 0, 5, 5]]])
    scene = SimpleNamespace(depths=torch.full((1, 2, 4), 2.0), K=K[None], c2w=torch.eye(4)[None], height=2, width=4,
                            load_ground_truth=lambda ids: (gt_sem, gt_inst))
    pts, s, i = p3.labelled_points_from_frames(scene, [0], stride=1, voxel=None)
    # pixel (u, v) centre (u + 0.5, v + 0.5) -> x = (u + 0.5 - 2) * 2, y = (v + 0.5 - 1) * 2, z = 2
    assert pts[:, 2].tolist() == [2.0] * 8 and sorted(set(pts[:, 0].tolist())) == [-3.0, -1.0, 1.0, 3.0]
    assert s.tolist() == [1, 1, 2, 2, 1, 1, 2, 2] and i.tolist() == [0, 0, 5, 5, 0, 0, 5, 5]
    # 10 m voxels: one cell per quadrant of signs of (x, y) around the origin, each keeping its first
    # point: (u, v) = (0, 0) wall, (2, 0) chair, (0, 1) wall, (2, 1) chair
    pts, s, _ = p3.labelled_points_from_frames(scene, [0], stride=1, voxel=10.0)
    assert pts.shape[0] == 4 and sorted(s.tolist()) == [1, 1, 2, 2]


def test_points3d_hook_keys():
    centres = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    points = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    m = p3.points3d_metrics(points, np.array([1, 2]), np.array([0, 1]), centres, np.array([1, 2]), np.array([0, 8]),
                            CLASSES, radius=0.1)
    assert m == {"test/3d/miou": 1.0, "test/3d/macc": 1.0, "test/3d/mcov": 1.0, "test/3d/mwcov": 1.0,
                 "test/3d/labelled": 1.0}


def _write_scannet_scan(d):
    """A 6-vertex ScanNet-layout scan: mesh PLY with a face list after the vertices, NYU40 labels
    (1 wall, 5 chair), two segments per object, one chair object in the aggregation."""
    d.mkdir()
    xyz = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [1, 0, 0], [1.1, 0, 0], [1.2, 0, 0]], np.float32)
    vt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                   ("alpha", "u1"), ("label", "<u2")])
    v = np.zeros(6, vt)
    v["x"], v["y"], v["z"] = xyz.T
    v["label"] = [1, 1, 1, 5, 5, 5]
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex 6\nproperty float x\nproperty float y\n"
              "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
              "property uchar alpha\nproperty ushort label\nelement face 1\n"
              "property list uchar int vertex_indices\nend_header\n")
    face = np.array([3], np.uint8).tobytes() + np.array([0, 1, 2], "<i4").tobytes()
    (d / "scene0001_00_vh_clean_2.labels.ply").write_bytes(header.encode() + v.tobytes() + face)
    (d / "scene0001_00_vh_clean_2.0.010000.segs.json").write_text('{"segIndices": [7, 7, 8, 20, 20, 21]}')
    (d / "scene0001_00.aggregation.json").write_text(
        '{"segGroups": [{"id": 0, "objectId": 0, "segments": [7, 8], "label": "wall"},'
        ' {"id": 1, "objectId": 1, "segments": [20, 21], "label": "chair"}]}')
    return d


def test_read_scannet_points_maps_nyu40_and_segment_groups(tmp_path):
    lm = LabelMap((LabelRow(1, "1", "wall", 1, 0, 1), LabelRow(2, "5", "chair", 2, 1, 1)))
    pts, sem, inst = p3.read_scannet_points(_write_scannet_scan(tmp_path / "scan"), lm)
    assert pts.shape == (6, 3) and pts[4].tolist() == pytest.approx([1.1, 0, 0])
    assert sem.tolist() == [1, 1, 1, 2, 2, 2] and inst.tolist() == [1, 1, 1, 2, 2, 2]
    with pytest.raises(ValueError, match="nyu40"):
        p3.read_scannet_points(tmp_path / "scan", LabelMap.from_classes(CLASSES))
    with pytest.raises(FileNotFoundError, match="aggregation"):
        (tmp_path / "scan" / "scene0001_00.aggregation.json").unlink()
        p3.read_scannet_points(tmp_path / "scan", lm)


def test_cli_scores_a_point_cloud_against_a_scannet_scan(tmp_path, capsys):
    from psplat.core.ply import write_gaussian_ply

    scan = _write_scannet_scan(tmp_path / "scan")
    lm = tmp_path / "map.csv"
    lm.write_text("idx,nyu40,class,label,thing,evaluated\n1,1,wall,1,0,1\n2,5,chair,2,1,1\n")
    (tmp_path / "classes.json").write_text(
        '[{"id": 0, "name": "void", "thing": false}, {"id": 1, "name": "wall", "thing": false},'
        ' {"id": 2, "name": "chair", "thing": true}]')
    # Gaussians on the wall vertices (wall) and on two of the chair's (chair, query 4); the third chair
    # vertex (1.2) is 0.1 m from the nearest Gaussian, outside a 0.05 m radius -> void.
    n = 5
    means = torch.tensor([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [1, 0, 0], [1.1, 0, 0]], dtype=torch.float32)
    write_gaussian_ply(tmp_path / "pc.ply", means, torch.full((n, 3), 0.01), torch.tensor([[1.0, 0, 0, 0]] * n),
                       torch.full((n,), 0.5), torch.full((n, 3), 0.5),
                       extra={"semantic_class": torch.tensor([1, 1, 1, 2, 2], dtype=torch.int32),
                              "instance_query": torch.tensor([0, 0, 0, 4, 4], dtype=torch.int32)})
    assert p3.main([str(tmp_path / "pc.ply"), "--scannet", str(scan), "--label-map", str(lm), "--radius", "0.05",
                    "--classes", str(tmp_path / "classes.json"), "--json", str(tmp_path / "m.json")]) == 0
    m = __import__("json").loads((tmp_path / "m.json").read_text())["metrics"]
    # semantics: wall 3/3; chair TP 2 of 3 (one point void): IoU 2/3, Acc 2/3 -> mIoU (1 + 2/3)/2.
    # coverage over the chair's 3 points (wall instances are stuff): ids {4: 2 pts, 0: 1 pt} vs GT chair:
    # the best assignment is id 4, IoU 2/3.
    assert m["miou"] == pytest.approx(5 / 6) and m["macc"] == pytest.approx(5 / 6)
    assert m["mcov"] == pytest.approx(2 / 3) and m["mwcov"] == pytest.approx(2 / 3)
    assert "6 GT points" in capsys.readouterr().out
