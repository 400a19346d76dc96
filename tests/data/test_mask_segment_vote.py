"""Whole pseudo segments relabelled by the other views (psplat/mask_repair/segment_vote.py):
hand-worked rule, planted flips, and a brute force of the whole chain."""


import numpy as np
import pytest
import torch

from psplat.mask_repair.segment_vote import (
    relabel_segments,
    repair_flipped_segments,
    segment_index,
)
from tests.data.repair_defaults import vote_kwargs
from tests.data.test_mask_view_vote import _plane_views, _same_view_scene, _scene
from tests.data.vote_reference import foreign_votes

WALL, FLOOR, CHAIR, TABLE = 1, 2, 3, 4
THING = torch.tensor([False, False, False, True, True])  # void, wall, floor, chair, table


def test_segment_index_hand_worked():
    sem = torch.tensor([[1, 1, 0, 1],
                        [3, 3, 4, 4],
                        [3, 3, 3, 2]])
    ins = torch.tensor([[0, 0, 0, 0],
                        [1, 1, 1, 1],
                        [2, 2, 0, 0]])
    seg, seg_class = segment_index(sem, ins, THING)
    # one wall segment (both pieces), chair #1, chair #2, the id-less chair pixel, table #1, floor
    names = {(int(seg_class[s]), tuple(sorted(map(tuple, (seg == s).nonzero().tolist())))) for s in range(len(seg_class))}
    assert names == {
        (1, ((0, 0), (0, 1), (0, 3))), (3, ((1, 0), (1, 1))), (3, ((2, 0), (2, 1))), (3, ((2, 2),)),
        (4, ((1, 2), (1, 3))), (2, ((2, 3),)),
    }
    assert seg[0, 2] == -1 and len(seg_class) == 6


def test_relabel_rule_hand_worked():
    # four segments over 4 pixels each (one pixel per segment row below)
    seg = torch.tensor([0, 1, 2, 3])
    seg_class = torch.tensor([CHAIR, CHAIR, WALL, TABLE])
    votes = torch.zeros(4, 5, dtype=torch.int32)
    votes[0] = torch.tensor([0, 10, 0, 20, 70])  # chair: things vote table 70/90 (own 20/90 = 0.22) -> table
    votes[1] = torch.tensor([0, 80, 0, 5, 15])  # chair seen as wall by most (a thin pole): other kind -> kept
    votes[2] = torch.tensor([0, 30, 70, 0, 0])  # wall: own 0.3 > 0.25 -> kept
    votes[3] = torch.tensor([0, 0, 0, 40, 9])  # table: chair 40 of 49, but under min_votes = 50 -> kept
    new = relabel_segments(seg, seg_class, votes, THING, 0.25, 0.5, 50)
    assert new.tolist() == [TABLE, CHAIR, WALL, TABLE]
    votes[2] = torch.tensor([0, 20, 80, 0, 0])  # wall: own 0.2, floor 0.8 -> floor
    votes[3] = torch.tensor([0, 0, 0, 45, 10])  # 55 votes now: chair 0.82 -> chair
    new = relabel_segments(seg, seg_class, votes, THING, 0.25, 0.5, 50)
    assert new.tolist() == [TABLE, CHAIR, FLOOR, CHAIR]
    # the new class needs min_new_share of its kind's votes: three-way split stays
    votes[0] = torch.tensor([0, 0, 0, 20, 40])
    assert relabel_segments(seg[:1], seg_class[:1], votes[:1], torch.tensor([False, False, False, True, True]),
                            0.25, 0.7, 50).tolist() == [CHAIR]


def test_planted_flips_are_repaired_and_boundaries_thin_parts_and_test_frames_left_alone():
    sem, ins, depth, K, c2w = _same_view_scene(frames=6)
    sem[0, 2:5, 2:5] = TABLE  # frame 0: the chair segment flipped to table (its id stays)
    sem[1][sem[1] == WALL] = FLOOR  # frame 1: the whole wall segment flipped to floor
    sem[2, 2:5, 5] = CHAIR  # frame 2: the chair spills one column onto the wall (a boundary error)
    ins[2, 2:5, 5] = 1
    sem[3, 0, 0:2] = CHAIR  # frame 3: a second chair the others call wall (a thin structure they miss)
    ins[3, 0, 0:2] = 2
    sem[5] = TABLE  # frame 5 (a test frame): never changed, never votes
    before, before_ins = sem.copy(), ins.copy()
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=[0, 1, 2, 3, 4])
    got = repair_flipped_segments(scene, **vote_kwargs(views=4, depth_tol=0.03, min_votes=1))
    new_sem, new_ins = scene.pseudo_semantic.numpy(), scene.pseudo_instance.numpy()
    want = before.copy()
    want[0, 2:5, 2:5] = CHAIR
    want[1][before[1] == FLOOR] = WALL
    assert np.array_equal(new_sem, want)
    assert np.array_equal(new_ins, before_ins)  # ids are never touched
    assert got["segments"] == 2
    assert got["pixels"] == pytest.approx((9 + (6 * 8 - 9)) / (5 * 6 * 8))
    assert np.array_equal(scene.pseudo_semantic_as_read.numpy(), before)


def _brute_force_repair(labels, ins, depths, K, c2w, sources_of, thing, own_max, new_min, min_votes, tol):
    """The whole rule in plain python: segments by dict, votes by the brute-force projection."""
    out = labels.copy()
    num_classes = len(thing)
    for a in range(labels.shape[0]):
        votes = foreign_votes(labels, depths, K, c2w, a, sources_of[a], num_classes, tol)
        per = {}
        for v in range(labels.shape[1]):
            for u in range(labels.shape[2]):
                c = labels[a, v, u]
                if c == 0:
                    continue
                key = (c, ins[a, v, u] if thing[c] and ins[a, v, u] > 0 else 0)
                per.setdefault(key, np.zeros(num_classes, int))
                per[key] += votes[v, u]
        for (c, i), count in per.items():
            kind = [k for k in range(1, num_classes) if thing[k] == thing[c]]
            n_kind, n_all = sum(count[k] for k in kind), count[1:].sum()
            if n_kind < min_votes or n_kind < 0.5 * n_all:
                continue
            best = max(kind, key=lambda k: (count[k], -k))  # ties to the lower id, as torch's max
            if count[c] / n_kind <= own_max and count[best] / n_kind >= new_min and best != c:
                for v in range(labels.shape[1]):
                    for u in range(labels.shape[2]):
                        if labels[a, v, u] == c and (ins[a, v, u] if thing[c] and ins[a, v, u] > 0 else 0) == i:
                            out[a, v, u] = best
    return out


def test_matches_brute_force_on_views_of_a_plane():
    labels, depths, K, c2w = _plane_views(n=4, seed=3)
    rng = np.random.default_rng(1)
    # a few large segments per frame so the rule has something to decide
    labels = torch.from_numpy(np.repeat(np.repeat(rng.integers(1, 5, size=(4, 3, 4)), 3, 1), 3, 2)[:, :9, :11])
    ins = torch.from_numpy(rng.integers(0, 3, size=labels.shape))
    ins[~THING[labels]] = 0
    labels[0, :5, :6] = TABLE  # plant contradicted segments
    ins[0, :5, :6] = 2
    labels[1][labels[1] == WALL] = FLOOR
    from psplat.multiview.exposure import neighbours

    sources_of = neighbours(c2w, 3).tolist()
    scene = _scene(labels.numpy().astype(np.uint8), ins.numpy().astype(np.uint8), depths.numpy(), K, c2w,
                   train_ids=[0, 1, 2, 3])
    for own_max, new_min in [(0.25, 0.5), (0.45, 0.5)]:
        scene = _scene(labels.numpy().astype(np.uint8), ins.numpy().astype(np.uint8), depths.numpy(), K, c2w,
                       train_ids=[0, 1, 2, 3])
        repair_flipped_segments(scene, views=3, depth_tol=0.05, max_own_share=own_max, min_new_share=new_min,
                                min_votes=3)
        want = _brute_force_repair(labels.numpy(), ins.numpy(), depths.double().numpy(), K.double().numpy(),
                                   c2w.double().numpy(), sources_of, THING.numpy(), own_max, new_min, 3, 0.05)
        assert np.array_equal(scene.pseudo_semantic.numpy(), want)
    assert not np.array_equal(want, labels.numpy())  # the comparison is not vacuous


def test_bad_settings_name_their_key():
    sem, ins, depth, K, c2w = _same_view_scene()
    scene = _scene(sem, ins, depth, K, c2w, train_ids=[0, 1, 2])
    with pytest.raises(ValueError, match="mask_repair.segment_vote"):
        repair_flipped_segments(scene, **vote_kwargs(views=0))
    with pytest.raises(ValueError, match="mask_repair.vote_depth_tol"):
        repair_flipped_segments(scene, **vote_kwargs(views=2, depth_tol=0.0))
    with pytest.raises(ValueError, match="mask_repair.segment_vote_own_share"):
        repair_flipped_segments(scene, **vote_kwargs(views=2, max_own_share=0.6, min_new_share=0.5))


def test_the_config_key_reaches_the_scene_and_labels_get_more_right(tmp_path):
    """mask_repair.segment_vote through load_scene_from_config on a small embedded scene at twice
    the default noise: training labels change, get closer to the ground truth, test frames not."""
    from psplat.train.job import load_scene_from_config
    from tests.data.embedded import noisy_embedded_data_config

    cfg = noisy_embedded_data_config(tmp_path, 64, 48, 24, "mask_repair.segment_vote=8")
    scene = load_scene_from_config(cfg)
    ids = list(scene.train_ids)
    gs, _ = scene.load_ground_truth(ids, (scene.width, scene.height))
    gs = np.stack([np.asarray(g) for g in gs])

    def wrong(sem):
        lab = (sem > 0) & (gs > 0)
        return ((sem != gs) & lab).sum() / lab.sum()

    cfg.mask_repair.segment_vote = None
    plain = load_scene_from_config(cfg)
    voted_sem, plain_sem = scene.pseudo_semantic[ids].numpy(), plain.pseudo_semantic[ids].numpy()
    assert (voted_sem != plain_sem).any()
    assert wrong(voted_sem) < wrong(plain_sem)
    test = list(scene.test_ids)
    assert np.array_equal(scene.pseudo_semantic[test].numpy(), plain.pseudo_semantic[test].numpy())
    assert np.array_equal(scene.pseudo_instance.numpy(), plain.pseudo_instance.numpy())


def test_a_relabelled_segment_never_fuses_with_a_same_id_instance_of_its_new_class():
    """Layouts that number instances per class: chairs A (#1) and B (#2) in every frame; in
    frame 0 chair B is called table, numbered table #1. Repaired to chair, it must not become a
    second piece of chair #1."""
    sem, ins, depth, K, c2w = _same_view_scene(frames=4)  # chair A: rows 2-4, cols 2-4, id 1
    sem[:, 0:2, 5:8] = CHAIR  # chair B
    ins[:, 0:2, 5:8] = 2
    sem[0, 0:2, 5:8] = TABLE  # frame 0: chair B called table #1
    ins[0, 0:2, 5:8] = 1
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=[0, 1, 2, 3])
    repair_flipped_segments(scene, **vote_kwargs(views=3, depth_tol=0.03, min_votes=1))
    new_sem, new_ins = scene.pseudo_semantic[0].numpy(), scene.pseudo_instance[0].numpy()
    assert (new_sem[0:2, 5:8] == CHAIR).all()
    assert (new_ins[2:5, 2:5] == 1).all()  # chair A keeps its id
    assert (new_ins[0:2, 5:8] == 2).all()  # chair B: a fresh id (the frame's largest + 1), not A's 1
    assert np.array_equal(scene.pseudo_instance[1].numpy(), ins[1])  # other frames untouched


def test_no_fresh_id_beyond_the_id_storage():
    from psplat.mask_repair.segment_vote import _keep_instances_apart

    sem = torch.tensor([[TABLE, TABLE, TABLE, TABLE]])
    seg = torch.tensor([[0, 0, 1, 1]])
    ins = torch.tensor([[2, 2, 2, 2]])  # segment 0 relabelled to table, where table #2 (segment 1) is
    _keep_instances_apart(sem, ins, seg, torch.tensor([True, False]), THING, 255)
    assert ins.tolist() == [[3, 3, 2, 2]]
    ins = torch.tensor([[2, 2, 2, 255]])  # no id left in uint8: keeps its id
    _keep_instances_apart(sem, ins, seg, torch.tensor([True, False]), THING, 255)
    assert ins.tolist() == [[2, 2, 2, 255]]


