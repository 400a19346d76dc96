"""mask_repair.depth_tol: pseudo-mask pixels whose depth does not fit their segment become void."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from psplat.data.frames import FrameStack
from psplat.mask_repair.depth_check import depth_outliers, void_depth_outliers

CHAIR, FLOOR = 5, 2  # thing, stuff


def _frame():
    """40 x 40: floor at 3 m everywhere; a chair (instance 1) at 2 m in the square [10, 30)^2.
    Its pseudo mask is dilated by 3 px on the right (over floor), and 2 chair columns on the left
    are labelled floor (the mask eroded there)."""
    depth = np.full((40, 40), 3.0, np.float32)
    depth[10:30, 10:30] = 2.0
    sem = np.full((40, 40), FLOOR)
    ins = np.zeros((40, 40), np.int64)
    sem[10:30, 12:33], ins[10:30, 12:33] = CHAIR, 1  # true chair columns 10-29; 12-29 labelled, 30-32 spill
    return sem, ins, depth


def test_spill_of_a_thing_behind_it_and_of_stuff_in_front_of_it_is_found():
    sem, ins, depth = _frame()
    bad = depth_outliers(sem, ins, depth, [CHAIR], rel_tol=0.1, window=21)
    spill_out = np.zeros_like(bad)
    spill_out[10:30, 30:33] = True  # chair label on floor, behind the chair
    spill_in = np.zeros_like(bad)
    spill_in[10:30, 10:12] = True  # floor label on the chair, in front of the floor
    assert np.array_equal(bad, spill_out | spill_in)


def test_consistent_masks_missing_depth_and_void_are_left_alone():
    sem, ins, depth = _frame()
    sem[10:30, 10:33], ins[10:30, 10:33] = FLOOR, 0
    sem[10:30, 10:30], ins[10:30, 10:30] = CHAIR, 1  # the exact masks
    assert not depth_outliers(sem, ins, depth, [CHAIR], 0.1).any()
    sem, ins, depth = _frame()
    depth[:, 30:] = 0.0  # no depth where the spill is
    sem[0, 0] = 0  # void stays void
    bad = depth_outliers(sem, ins, depth, [CHAIR], 0.1)
    assert not bad[:, 30:].any() and bad[10:30, 10:12].all() and not bad[0, 0]


def test_two_instances_of_one_class_are_separate_segments():
    # Two chairs side by side at different depths: each is consistent with itself.
    sem = np.full((30, 60), FLOOR)
    ins = np.zeros((30, 60), np.int64)
    depth = np.full((30, 60), 4.0, np.float32)
    sem[5:25, 5:25], ins[5:25, 5:25], depth[5:25, 5:25] = CHAIR, 1, 2.0
    sem[5:25, 25:45], ins[5:25, 25:45], depth[5:25, 25:45] = CHAIR, 2, 3.0
    assert not depth_outliers(sem, ins, depth, [CHAIR], 0.1).any()
    # One segment over both (a merged mask) would flag the far chair's near edge.
    ins[5:25, 25:45] = 1
    assert depth_outliers(sem, ins, depth, [CHAIR], 0.1)[5:25, 25:30].any()


def test_void_depth_outliers_replaces_the_scene_stacks_and_reports_the_share():
    sem, ins, depth = _frame()
    scene = SimpleNamespace(
        pseudo_semantic=FrameStack(np.stack([sem, sem]).astype(np.uint8), torch.long),
        pseudo_instance=FrameStack(np.stack([ins, ins]).astype(np.uint8), torch.long),
        depths=FrameStack(np.stack([depth, depth]), torch.float32),
        classes=SimpleNamespace(thing_ids=[CHAIR]), pseudo_semantic_as_read=None, pseudo_instance_as_read=None)
    before = scene.pseudo_semantic.numpy().copy()
    share = void_depth_outliers(scene, 0.1, 21)
    assert share == pytest.approx(2 * (20 * 3 + 20 * 2) / (2 * 40 * 40))
    assert (scene.pseudo_semantic[0] == 0).sum() == 100 and (scene.pseudo_instance[1][10:30, 30:33] == 0).all()
    assert np.array_equal(before, np.stack([sem, sem]))  # the input arrays were not written
    assert np.array_equal(scene.pseudo_semantic_as_read.numpy(), before)  # kept for the pseudo/ figures
    with pytest.raises(ValueError, match="mask_repair.depth_tol"):
        void_depth_outliers(scene, 1.5, 21)
    with pytest.raises(ValueError, match="mask_repair.depth_window"):
        void_depth_outliers(scene, 0.1, window=4)
