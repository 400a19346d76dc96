"""The views' vote on pseudo labels (psplat/mask_repair/view_vote.py): brute force and planted cases."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from psplat.data.frames import FrameStack
from psplat.data.synthetic.camera import look_at
from psplat.mask_repair.view_vote import vote_frame, vote_pseudo_masks
from tests.data.repair_defaults import view_vote_kwargs
from tests.data.vote_reference import foreign_votes

WALL, FLOOR, CHAIR, TABLE = 1, 2, 3, 4


def _brute_force(labels, depths, K, c2w, target, sources, num_classes, tol):
    """The rule on the brute-force votes: the frame's own label plus the sources', majority."""
    votes = foreign_votes(labels, depths, K, c2w, target, sources, num_classes, tol)
    own = labels[target]
    h, w = own.shape
    out = own.copy()
    for v in range(h):
        for u in range(w):
            if depths[target, v, u] <= 0:
                continue
            count = votes[v, u].copy()
            if own[v, u] > 0:
                count[own[v, u]] += 1
            if count.sum() > 0:
                out[v, u] = int(np.argmax(count))  # numpy's argmax: ties to the lower id, as torch's
    return out


def _plane_views(n=4, h=9, w=11, seed=0):
    """n cameras around a tilted plane (its depth per view computed exactly), random labels."""
    rng = np.random.default_rng(seed)
    K = torch.tensor([[9.0, 0, w / 2], [0, 9.0, h / 2], [0, 0, 1]]).repeat(n, 1, 1)
    c2w = torch.stack([torch.tensor(look_at(np.array([0.3 * np.cos(a), 0.3 * np.sin(a), 2.0]), np.zeros(3)),
                                     dtype=torch.float32) for a in np.linspace(0, 1.5, n)])
    normal, offset = np.array([0.1, -0.2, 1.0]), 0.05  # plane n . x = offset
    depths = np.zeros((n, h, w))
    for i in range(n):
        rot, t = c2w[i, :3, :3].double().numpy(), c2w[i, :3, 3].double().numpy()
        for v in range(h):
            for u in range(w):
                ray = rot @ np.array([(u + 0.5 - w / 2) / 9.0, (v + 0.5 - h / 2) / 9.0, 1.0])
                depths[i, v, u] = (offset - normal @ t) / (normal @ ray)
    depths[rng.random(depths.shape) < 0.1] = 0  # holes
    labels = rng.integers(0, 4, size=(n, h, w))
    return torch.from_numpy(labels), torch.from_numpy(depths).float(), K, c2w


@pytest.mark.parametrize("tol", [0.03, 0.3])
def test_vote_frame_matches_brute_force(tol):
    labels, depths, K, c2w = _plane_views()
    for target in range(4):
        sources = [j for j in range(4) if j != target]
        got = vote_frame(labels, depths, K, c2w, target, sources, 4, tol)
        want = _brute_force(labels.numpy(), depths.double().numpy(), K.double().numpy(), c2w.double().numpy(),
                            target, sources, 4, tol)
        assert np.array_equal(got.numpy(), want)
    # not a vacuous comparison: the vote changed labels of the target
    assert (vote_frame(labels, depths, K, c2w, 0, [1, 2, 3], 4, 0.3) != labels[0]).any()


def _same_view_scene(frames=3, h=6, w=8):
    """Cameras at one pose looking at a flat wall 2 m away: every pixel sees the same point."""
    K = torch.tensor([[8.0, 0, w / 2], [0, 8.0, h / 2], [0, 0, 1]]).repeat(frames, 1, 1)
    c2w = torch.eye(4).repeat(frames, 1, 1)
    depth = np.full((frames, h, w), 2.0, np.float32)
    sem = np.full((frames, h, w), WALL, np.uint8)
    ins = np.zeros((frames, h, w), np.uint8)
    sem[:, 2:5, 2:5] = CHAIR
    ins[:, 2:5, 2:5] = 1
    return sem, ins, depth, K, c2w


def _scene(sem, ins, depth, K, c2w, train_ids):
    return SimpleNamespace(
        pseudo_semantic=FrameStack(sem, torch.long), pseudo_instance=FrameStack(ins, torch.long),
        depths=FrameStack(depth, torch.float32), K=K, c2w=c2w, train_ids=train_ids,
        classes=SimpleNamespace(thing_ids=[CHAIR, TABLE]), height=sem.shape[1], width=sem.shape[2],
        pseudo_semantic_as_read=None, pseudo_instance_as_read=None)


def test_a_flipped_segment_and_a_spill_are_outvoted_and_a_missed_one_filled():
    sem, ins, depth, K, c2w = _same_view_scene(frames=5)
    sem[0, 2:5, 2:5] = TABLE  # frame 0: the chair flipped to table (its instance id stays)
    sem[1, 2:5, 5] = CHAIR  # frame 1: the chair's mask spills one column onto the wall
    ins[1, 2:5, 5] = 1
    sem[2, 2:5, 2:5] = 0  # frame 2: the chair missed
    ins[2, 2:5, 2:5] = 0
    sem[4] = TABLE  # frame 4 (a test frame): never voted, never votes
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=[0, 1, 2, 3])
    before = sem.copy()
    got = vote_pseudo_masks(scene, **view_vote_kwargs(views=3, depth_tol=0.03))
    new_sem, new_ins = scene.pseudo_semantic.numpy(), scene.pseudo_instance.numpy()
    # frame 0: chair (frames 1 and 3) beats table (its own); the segment keeps its instance id
    assert (new_sem[0, 2:5, 2:5] == CHAIR).all() and (new_ins[0, 2:5, 2:5] == 1).all()
    # frame 1's spill column: wall (frames 0, 2, 3) beats chair (its own), and the instance id is dropped
    assert (new_sem[1, 2:5, 5] == WALL).all() and (new_ins[1, 2:5, 5] == 0).all()
    assert (new_sem[1, 2:5, 2:5] == CHAIR).all() and (new_ins[1, 2:5, 2:5] == 1).all()
    # frame 2: the missed chair is filled in (frames 1 and 3 against frame 0's table), without an
    # instance id (ids are per frame, not voted)
    assert (new_sem[2, 2:5, 2:5] == CHAIR).all() and (new_ins[2, 2:5, 2:5] == 0).all()
    assert np.array_equal(new_sem[3], before[3]) and np.array_equal(new_sem[4], before[4])
    assert got["relabelled"] == pytest.approx((9 + 3 + 9) / (4 * 6 * 8))
    assert got["filled"] == pytest.approx(9 / (4 * 6 * 8))
    assert np.array_equal(scene.pseudo_semantic_as_read.numpy(), before)  # kept for the pseudo/ figures


def test_an_occluder_does_not_vote_for_what_it_hides_and_no_depth_keeps_the_label():
    sem, ins, depth, K, c2w = _same_view_scene(frames=3)
    sem[0, 0, 0] = FLOOR  # frame 0 says floor at a pixel the others call wall...
    depth[1:, 0, 0] = 1.0  # ...but in frames 1 and 2 something 1 m nearer stands there: no vote
    sem[0, 5, 7] = FLOOR
    depth[0, 5, 7] = 0.0  # no depth in frame 0: its label stays whatever the others say
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=[0, 1, 2])
    vote_pseudo_masks(scene, **view_vote_kwargs(views=2, depth_tol=0.03))
    assert scene.pseudo_semantic[0][0, 0] == FLOOR and scene.pseudo_semantic[0][5, 7] == FLOOR
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=[0, 1, 2])
    vote_pseudo_masks(scene, **view_vote_kwargs(views=2, depth_tol=0.9))  # a loose tolerance lets the occluder vote
    assert scene.pseudo_semantic[0][0, 0] == WALL


def test_bad_settings_name_their_key():
    sem, ins, depth, K, c2w = _same_view_scene()
    scene = _scene(sem, ins, depth, K, c2w, train_ids=[0, 1, 2])
    with pytest.raises(ValueError, match="mask_repair.view_vote"):
        vote_pseudo_masks(scene, **view_vote_kwargs(views=0))
    with pytest.raises(ValueError, match="mask_repair.vote_depth_tol"):
        vote_pseudo_masks(scene, **view_vote_kwargs(views=2, depth_tol=1.5))
