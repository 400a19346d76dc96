"""head.num_queries=auto: the instance-count estimate on planted anchors, and the per-frame warning."""

import logging
from types import SimpleNamespace

import torch

from psplat.data.classes import ClassInfo, ClassTable
from psplat.heads.query_init import estimate_instance_count, frame_depth, resolve_num_queries

CLASSES = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "chair", True), ClassInfo(2, "table", True)))


def _scene(frames=10, segments_in_frame0=2):
    """Cameras at the origin looking down +z (no depth), 40x30 pixels."""
    K = torch.tensor([[20.0, 0, 20], [0, 20.0, 15], [0, 0, 1]])
    inst = torch.zeros(frames, 30, 40, dtype=torch.long)
    sem = torch.zeros_like(inst)
    for j in range(segments_in_frame0):
        inst[0, :, 2 * j:2 * j + 2] = j + 1
        sem[0, :, 2 * j:2 * j + 2] = 1
    return SimpleNamespace(c2w=torch.eye(4).expand(frames, 4, 4).clone(), K=K.expand(frames, 3, 3).clone(),
                           width=40, height=30, has_depth=False, points=None, train_ids=list(range(frames)),
                           frame_names=[str(i) for i in range(frames)], classes=CLASSES,
                           pseudo_instance=inst, pseudo_semantic=sem, depths=torch.zeros(frames, 30, 40))


def _anchors():
    """Planted: chairs A (0,0,3), B (0.5,0,3), D (0,0.5,3), E (0.2,0.5,3) (D-E closer than the
    linkage radius: one cluster, but seen side by side), table C (-0.5,0,3), all in frames 0..9;
    a one-off 'chair' mask (a flipped class) at (1, 0.2, 3) in frame 3 only."""
    objects = [((0, 0, 3), 1), ((0.5, 0, 3), 1), ((0, 0.5, 3), 1), ((0.2, 0.5, 3), 1), ((-0.5, 0, 3), 2)]
    pts, cls, frm = [], [], []
    for f in range(10):
        for k, (p, c) in enumerate(objects):
            jitter = 0.01 * torch.tensor([((f * 7 + k) % 5) - 2.0, ((f * 3 + k) % 5) - 2.0, 0.0])
            pts.append(torch.tensor(p, dtype=torch.float32) + jitter)
            cls.append(c)
            frm.append(f)
    pts.append(torch.tensor([1.0, 0.2, 3.0]))
    cls.append(1)
    frm.append(3)
    return torch.stack(pts), torch.tensor(cls), torch.tensor(frm)


def test_estimate_counts_planted_objects_splits_chained_neighbours_and_drops_one_offs():
    assert estimate_instance_count(_scene(), *_anchors()) == 5
    # without the side-by-side evidence (D, E never in one frame) they are one object
    c, k, f = _anchors()
    e_masks = (c[:, 0] - 0.2).abs().lt(0.05) & (c[:, 1] - 0.5).abs().lt(0.05)
    f = torch.where(e_masks, f + 10, f)  # E seen only in frames 10..19
    assert estimate_instance_count(_scene(frames=20), c, k, f) == 4


def test_auto_adds_the_margin_and_an_int_warns_when_a_frame_has_more_segments(caplog):
    scene = _scene(segments_in_frame0=3)
    with caplog.at_level(logging.INFO, logger="psplat"):
        assert resolve_num_queries("auto", scene, _anchors()) == 6  # ceil(1.2 x 5)
    assert any("5 thing instances estimated" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="psplat"):
        assert resolve_num_queries(2, scene, _anchors()) == 2
    assert any("holds 3 thing segments but there are only 2 queries" in r.getMessage() for r in caplog.records)


def test_depth_free_frames_get_depth_from_the_sparse_points():
    scene = _scene()
    scene.points = torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.0, 3.0], [1.5, 0.0, 3.0]])
    d = frame_depth(scene, 0)
    # (0,0,2) and (0,0,3) hit pixel (u=20, v=15): the nearest wins; (1.5,0,3) -> u = 30
    assert d[15, 20] == 2.0 and d[15, 30] == 3.0 and int((d > 0).sum()) == 2


def test_auto_without_any_3d_anchor_falls_back_and_says_so(caplog):
    scene = _scene(segments_in_frame0=3)
    empty = (torch.zeros(0, 3), torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long))
    with caplog.at_level(logging.WARNING, logger="psplat"):
        assert resolve_num_queries("auto", scene, empty) == 24
    assert any("no pseudo-mask anchor has depth" in r.getMessage() for r in caplog.records)
