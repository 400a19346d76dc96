"""Pseudo-mask noise model: each failure mode on its own, at its configured rate."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.ndimage as ndi

from psplat.data.classes import ClassInfo, ClassTable
from psplat.data.pseudo_masks import PseudoMaskNoise, make_pseudo_masks

CLASSES = ClassTable(tuple(ClassInfo(i, n, i >= 4) for i, n in
                           enumerate(["void", "wall", "floor", "ceiling", "chair", "table", "box"])))
OFF = PseudoMaskNoise(boundary_jitter_px=0, thing_flip_rate=0, stuff_flip_rate=0, thing_miss_rate=0,
                      stuff_miss_rate=0, merge_rate=0)
# GT instances: id -> (class, rows, cols).  Chairs 1-2 touch, boxes 4-5 touch, box 6 stands alone.
THINGS = {1: (4, (20, 40), (4, 14)), 2: (4, (20, 40), (14, 24)), 3: (5, (26, 44), (28, 46)),
          4: (6, (30, 44), (50, 58)), 5: (6, (30, 44), (58, 66)), 6: (6, (8, 18), (70, 78))}
TOUCHING = [(1, 2), (4, 5)]


def gt_maps() -> tuple[np.ndarray, np.ndarray]:
    """[48, 80] semantic and instance maps: wall above floor, a void patch, six things."""
    sem = np.full((48, 80), 1, np.int64)
    sem[24:] = 2
    sem[:4, :20] = 3
    sem[2:6, 50:56] = 0
    inst = np.zeros_like(sem)
    for i, (c, (r0, r1), (c0, c1)) in THINGS.items():
        sem[r0:r1, c0:c1], inst[r0:r1, c0:c1] = c, i
    return sem, inst


def pseudo_of_instances(sem, inst, p_sem, p_inst) -> dict[int, tuple[set, set]]:
    """GT instance -> (pseudo classes, pseudo instance ids) over its pixels."""
    return {i: (set(np.unique(p_sem[inst == i]).tolist()), set(np.unique(p_inst[inst == i]).tolist()))
            for i in THINGS}


def test_no_noise_equals_gt_up_to_permutation():
    sem, inst = gt_maps()
    p_sem, p_inst = make_pseudo_masks(sem, inst, CLASSES, OFF, seed=0, frame_index=3)
    np.testing.assert_array_equal(p_sem, sem)
    np.testing.assert_array_equal(p_inst == 0, inst == 0)
    pairs = set(zip(inst.ravel().tolist(), p_inst.ravel().tolist()))
    assert len(pairs) == len(THINGS) + 1  # a bijection (plus 0 <-> 0)
    assert sorted(np.unique(p_inst).tolist()) == list(range(len(THINGS) + 1))  # ids 1..n


def test_ids_are_permuted_per_frame():
    sem, inst = gt_maps()
    mappings = set()
    for frame in range(8):
        _, p_inst = make_pseudo_masks(sem, inst, CLASSES, OFF, seed=0, frame_index=frame)
        mappings.add(tuple(int(p_inst[inst == i][0]) for i in THINGS))
    assert len(mappings) >= 6  # 6! orders: repeats in 8 frames would be a broken permutation


def test_deterministic_per_seed_and_frame():
    sem, inst = gt_maps()
    noise = PseudoMaskNoise()
    a = make_pseudo_masks(sem, inst, CLASSES, noise, seed=5, frame_index=2)
    b = make_pseudo_masks(sem, inst, CLASSES, noise, seed=5, frame_index=2)
    c = make_pseudo_masks(sem, inst, CLASSES, noise, seed=6, frame_index=2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def _rate(noise: PseudoMaskNoise, event, frames: int = 400) -> float:
    """Share of (frame, GT instance or pair) events over many frames."""
    sem, inst = gt_maps()
    hits = total = 0
    for frame in range(frames):
        p_sem, p_inst = make_pseudo_masks(sem, inst, CLASSES, noise, seed=1, frame_index=frame)
        h, t = event(pseudo_of_instances(sem, inst, p_sem, p_inst), p_sem)
        hits, total = hits + h, total + t
    return hits / total


def test_thing_flip_rate():
    flips = []

    def event(per, _):
        for i, (classes, _ids) in per.items():
            (c,) = classes
            if c != THINGS[i][0]:
                assert CLASSES.is_thing(c)  # things are confused with things
                flips.append(c)
        return sum(classes != {THINGS[i][0]} for i, (classes, _) in per.items()), len(per)

    rate = _rate(replace(OFF, thing_flip_rate=0.1), event)
    assert 0.075 < rate < 0.125
    assert set(flips) == {4, 5, 6}


def test_stuff_flip_rate():
    sem, inst = gt_maps()

    def event(_, p_sem):
        wall = set(np.unique(p_sem[(sem == 1) & (inst == 0)]).tolist())
        assert len(wall) == 1 and CLASSES.stuff_ids.count(next(iter(wall))) == 1
        return int(wall != {1}), 1

    rate = _rate(replace(OFF, stuff_flip_rate=0.2), event)
    assert 0.14 < rate < 0.26


def test_thing_miss_rate():
    def event(per, _):
        missed = [i for i, (classes, ids) in per.items() if classes == {0}]
        assert all(per[i][1] == {0} for i in missed)  # a missed segment is void: no instance either
        return len(missed), len(per)

    rate = _rate(replace(OFF, thing_miss_rate=0.05), event)
    assert 0.03 < rate < 0.07


def test_merge_rate_only_touching_same_class():
    def event(per, _):
        ids = {i: next(iter(v[1])) for i, v in per.items()}
        assert ids[6] not in (ids[4], ids[5]) and ids[3] not in (ids[1], ids[2])  # never non-touching
        return sum(ids[a] == ids[b] for a, b in TOUCHING), len(TOUCHING)

    rate = _rate(replace(OFF, merge_rate=0.3), event)
    assert 0.24 < rate < 0.36


def test_boundary_jitter_moves_boundaries_only():
    sem, inst = gt_maps()
    noise = replace(OFF, boundary_jitter_px=2.0)
    key = sem * 100 + inst
    # Distance (px) of each pixel to the nearest GT segment boundary.
    edge = np.zeros(key.shape, bool)
    edge[:, 1:] |= key[:, 1:] != key[:, :-1]
    edge[1:] |= key[1:] != key[:-1]
    dist = ndi.distance_transform_edt(~edge)
    changed_share = []
    for frame in range(20):
        p_sem, p_inst = make_pseudo_masks(sem, inst, CLASSES, noise, seed=0, frame_index=frame)
        changed = p_sem != sem
        changed_share.append(changed.mean())
        assert dist[changed].max(initial=0) <= 9  # a few px from a boundary, never in the middle
    assert 0.01 < np.mean(changed_share) < 0.2


def test_stuff_has_instance_zero_and_things_have_ids():
    sem, inst = gt_maps()
    for frame in range(30):
        p_sem, p_inst = make_pseudo_masks(sem, inst, CLASSES, PseudoMaskNoise(), seed=3, frame_index=frame)
        thing = np.isin(p_sem, CLASSES.thing_ids)
        assert (p_inst[~thing] == 0).all() and (p_inst[thing] > 0).all()
        ids = np.unique(p_inst[thing])
        np.testing.assert_array_equal(ids, np.arange(1, len(ids) + 1))  # 1..n, no gaps


def test_rates_are_validated():
    with pytest.raises(ValueError, match="merge_rate"):
        PseudoMaskNoise(merge_rate=1.5)


def test_scaled_noise_by_kind_and_capped():
    from psplat.data.pseudo_masks import NOISE_KINDS

    n = PseudoMaskNoise()
    assert n.scaled(1.0) == n
    flip = n.scaled(4.0, "flip")
    assert (flip.thing_flip_rate, flip.stuff_flip_rate) == (0.4, 0.2)
    assert replace(flip, thing_flip_rate=n.thing_flip_rate, stuff_flip_rate=n.stuff_flip_rate) == n
    assert n.scaled(5.0, "merge").merge_rate == 1.0  # a rate is capped at 1
    assert n.scaled(5.0, "boundary").boundary_jitter_px == 10.0  # a length is not
    assert n.scaled(3.0).jitter_cell_px == n.jitter_cell_px  # shape parameter untouched
    assert set(NOISE_KINDS) == {"boundary", "flip", "miss", "merge"}
    with pytest.raises(ValueError, match="noise kind"):
        n.scaled(2.0, "depth")
    with pytest.raises(ValueError, match=">= 0"):
        n.scaled(-1.0)


def test_more_noise_means_more_wrong_pixels():
    sem, inst = gt_maps()
    wrong = []
    for factor in (0.0, 1.0, 3.0):
        noise = PseudoMaskNoise().scaled(factor)
        errs = [(make_pseudo_masks(sem, inst, CLASSES, noise, 0, f)[0] != sem).mean() for f in range(20)]
        wrong.append(float(np.mean(errs)))
    assert wrong[0] == 0.0 and wrong[0] < wrong[1] < wrong[2]
