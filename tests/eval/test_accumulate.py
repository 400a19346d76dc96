"""SceneCounts (frames added one by one) scores exactly like evaluate_panoptic on the stack."""

import numpy as np
import pytest
import torch

from psplat.data.classes import ClassInfo, ClassTable
from psplat.eval.accumulate import SceneCounts, is_segment
from psplat.eval.metrics import METRIC_KEYS, evaluate_panoptic
from psplat.predict.fusion import drop_small_segments

CLASSES = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "a", True), ClassInfo(2, "b", True),
                      ClassInfo(3, "c", False), ClassInfo(4, "d", False)))
THINGS = torch.tensor(CLASSES.thing_ids)


def random_scene(seed, frames=6, h=12, w=16, n_inst=5, big_ids=False):
    """Blocky random maps (so segments overlap enough to match sometimes), GT void included."""
    rng = np.random.default_rng(seed)

    def blocky(high, shape):
        coarse = rng.integers(0, high, (shape[0], shape[1] // 4 + 1, shape[2] // 4 + 1))
        return coarse.repeat(4, 1).repeat(4, 2)[:, : shape[1], : shape[2]]

    shape = (frames, h, w)
    gs, ps = blocky(5, shape), blocky(5, shape)
    ps = np.where(rng.random(shape) < 0.8, gs, ps)  # mostly right, so some segments match
    gi = np.where(np.isin(gs, (1, 2)), blocky(n_inst, shape) + 1, 0)
    pi = np.where(rng.random(shape) < 0.85, gi * 3 + 1, blocky(n_inst * 4, shape))  # other ids
    pi = np.where(rng.random(shape) < 0.05, 0, pi)
    if big_ids:  # ids beyond the dense tabulation range take the sort fallbacks
        pi = pi * 9_000_011
    return ps, pi, gs, gi


def accumulated(ps, pi, gs, gi) -> SceneCounts:
    counts = SceneCounts()
    for f in range(len(ps)):
        counts.add(ps[f], pi[f], gs[f], gi[f])
    return counts


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("threshold", [0.0, 0.005, 0.08])
def test_random_scenes_score_identically(seed, threshold):
    ps, pi, gs, gi = random_scene(seed, big_ids=seed % 4 == 3)
    stacked = evaluate_panoptic(ps, pi, gs, gi, CLASSES, robust_threshold=threshold)
    framed = accumulated(ps, pi, gs, gi).evaluate(CLASSES, robust_threshold=threshold)
    assert set(stacked) == set(framed) == set(METRIC_KEYS)
    assert framed == stacked  # bit for bit, every key
    assert 0 < stacked["pq"] < 1 and 0 < stacked["miou"] < 1  # a case with matches and misses


def test_small_segment_rule_matches_the_stacked_one():
    for seed in range(6):
        ps, pi, gs, gi = random_scene(seed + 20, n_inst=8)
        pi = np.where(np.random.default_rng(seed).random(pi.shape) < 0.02, 777, pi)  # stray specks
        sem, inst = (torch.from_numpy(x) for x in (ps, pi))
        for min_px in (0, 5, 40):
            ds, di = drop_small_segments(sem, inst, THINGS, min_px)
            stacked = evaluate_panoptic(ds, di, gs, gi, CLASSES, robust_threshold=0.0)
            counts = accumulated(ps, pi, gs, gi)
            small = counts.small_things(CLASSES.thing_ids, min_px)
            framed = counts.without_small_things(CLASSES.thing_ids, min_px).evaluate(CLASSES, 0.0)
            assert framed == stacked, (seed, min_px)
            # The same segments, voided frame by frame, give the stacked maps.
            hit = is_segment(ps, pi, small)
            np.testing.assert_array_equal(np.where(hit, 0, ps), ds.numpy())
            np.testing.assert_array_equal(np.where(hit, 0, pi), di.numpy())
            assert (min_px == 0) == (len(small) == 0)


def test_hand_worked_case_split_over_frames():
    # The row of test_metrics.test_iou_0_6_with_false_positive_sq_rq_not_swapped, cut into 3
    # "frames" of 4, 3 and 3 pixels (plus 2 GT-void pixels that must not count).
    pred = "3 1:9 1:9 1:9 1:9 3 3 3 3 1:10 1:9 4"
    gt = "1:1 1:1 1:1 1:1 3 3 3 3 3 3 0 0"
    parse = lambda row: ([int(t.split(":")[0]) for t in row.split()],  # noqa: E731
                         [int(t.split(":")[1]) if ":" in t else 0 for t in row.split()])
    (ps, pi), (gs, gi) = (np.array(x) for x in parse(pred)), (np.array(x) for x in parse(gt))
    counts = SceneCounts()
    for a, b in ((0, 4), (4, 7), (7, 12)):
        counts.add(ps[a:b], pi[a:b], gs[a:b], gi[a:b])
    r = counts.evaluate(CLASSES, robust_threshold=0.0)
    # Thing (1, 9): inter 3, |P| 5 minus 1 on GT void, |G| 4 -> IoU 3 / (4 + 4 - 3) = 0.6, TP;
    # (1, 10) on GT stuff: FP -> class 1 PQ 0.6 / 1.5 = 0.4.  Stuff 3: IoU 4/7.  Class 4 only on
    # GT void: not present.  mIoU (GT-void pixels dropped): class 1 predicted on px 1-4 and 9,
    # GT px 0-3 -> 3 / (5 + 4 - 3) = 0.5; class 3 -> 4/7.
    assert r["pq_things"] == pytest.approx(0.4) and r["pq_stuff"] == pytest.approx(4 / 7)
    assert r["miou"] == pytest.approx((0.5 + 4 / 7) / 2)
    assert counts.num_pixels == 12
    rows, w = counts.table()
    assert w.sum() == 12 and len(w) == 7  # distinct combinations (px 1-3 and 5-8 share one each)


def test_table_does_not_depend_on_how_pixels_are_split():
    ps, pi, gs, gi = random_scene(3)
    one = SceneCounts()
    one.add(ps, pi, gs, gi)
    perm = np.random.default_rng(0).permutation(ps.size)
    many = SceneCounts()
    for chunk in np.array_split(perm, 7):
        many.add(*(x.reshape(-1)[chunk] for x in (ps, pi, gs, gi)))
    (r1, w1), (r2, w2) = one.table(), many.table()
    np.testing.assert_array_equal(w1, w2)
    for k in SceneCounts.COLUMNS:
        np.testing.assert_array_equal(r1[k], r2[k])


def test_bad_input_is_named():
    counts = SceneCounts()
    with pytest.raises(ValueError, match="identical shapes"):
        counts.add(np.zeros((2, 3), int), np.zeros((2, 3), int), np.zeros((3, 2), int), np.zeros((3, 2), int))
    with pytest.raises(ValueError, match="gt_inst"):
        counts.add(*[np.zeros(4, int)] * 3, -np.ones(4, int))
    with pytest.raises(ValueError, match="no pixels"):
        SceneCounts().evaluate(CLASSES)
