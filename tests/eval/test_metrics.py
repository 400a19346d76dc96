"""Hand-worked checks of the metric definitions in docs/metrics.md.

Expected numbers are derived in the comments, never by calling the code under test.
Unless a test is about class filtering it passes robust_threshold=0, so that tiny examples are not
dropped by the 0.5% rule.  Classes: 1, 2 things; 3, 4 stuff; 0 void.
"""

import numpy as np
import pytest
import torch

from psplat.data.classes import ClassInfo, ClassTable
from psplat.eval import METRIC_KEYS, evaluate_panoptic, instance_coverage, panoptic_quality, semantic_metrics

THINGS, STUFF = [1, 2], [3, 4]


def pq(ps, pi, gs, gi, t=0.0, class_filter="gt"):
    return panoptic_quality(np.array(ps), np.array(pi), np.array(gs), np.array(gi), THINGS, STUFF,
                            robust_threshold=t, class_filter=class_filter)


def pq_row(pred: str, gt: str, t=0.0):
    """PQ of one row of pixels written as class[:instance] tokens, e.g. "3 1:9 1:9 0"
    (no instance = 0), so a hand-worked case reads pixel by pixel."""
    def parse(row):
        toks = [tok.split(":") for tok in row.split()]
        return [int(c[0]) for c in toks], [int(c[1]) if len(c) > 1 else 0 for c in toks]

    (ps, pi), (gs, gi) = parse(pred), parse(gt)
    assert len(ps) == len(gs), "prediction and ground truth rows differ in length"
    return pq(ps, pi, gs, gi, t=t)


def blocks(*runs):
    """[(value, length), ...] -> flat list, for writing 1000-pixel scenes readably."""
    return [v for v, n in runs for _ in range(n)]


# ------------------------------------------------------------------------------------------ PQ

def test_perfect_prediction():
    sem = [[[1, 1, 2, 3], [3, 3, 4, 4]], [[1, 1, 2, 2], [3, 4, 4, 4]]]   # [F=2, H=2, W=4]
    inst = [[[5, 5, 7, 0], [0, 0, 0, 0]], [[5, 5, 7, 7], [0, 0, 0, 0]]]
    r = pq(sem, inst, sem, inst)
    for k in ("pq", "sq", "rq", "pq_things", "pq_stuff", "sq_things", "rq_stuff"):
        assert r[k] == pytest.approx(1.0)
    assert r["things"] == [1, 2] and r["stuff"] == [3, 4]


def test_instance_id_must_persist_across_frames():
    # 2 frames x 4 px. GT: thing 1 / inst 1 on px 0-1 of both frames (4 px); stuff 3 on px 2-3.
    gs = [[1, 1, 3, 3], [1, 1, 3, 3]]
    gi = [[1, 1, 0, 0], [1, 1, 0, 0]]
    # Same id in both frames: a single segment equal to GT -> TP with IoU 1.
    assert pq(gs, gi, gs, gi)["pq_things"] == pytest.approx(1.0)
    # Id changes 1 -> 2: two predicted segments of 2 px each; IoU = 2 / (2 + 4 - 2) = 0.5, not > 0.5.
    # Class 1: TP 0, FP 2, FN 1 -> PQ = RQ = 0.  Stuff 3 is perfect -> PQ 1.  Mean PQ = 0.5.
    r = pq(gs, [[1, 1, 0, 0], [2, 2, 0, 0]], gs, gi)
    c1 = r["per_class"][1]
    assert (c1["tp"], c1["fp"], c1["fn"]) == (0, 2, 1)
    assert c1["pq"] == 0.0 and r["pq_things"] == 0.0
    assert r["pq"] == pytest.approx(0.5)


def test_iou_0_6_with_false_positive_sq_rq_not_swapped():
    # One frame of 10 px.
    # GT:   px 0-3 thing 1 inst 1 (4 px), px 4-9 stuff 3 (6 px).
    # Pred: px 1-4 thing 1 inst 9 (4 px), px 9 thing 1 inst 10 (1 px), px 0,5-8 stuff 3 (5 px).
    r = pq_row(pred="3   1:9 1:9 1:9 1:9 3 3 3 3 1:10",
               gt="1:1 1:1 1:1 1:1 3   3 3 3 3 3")
    # Thing (1,9) vs (1,1): inter px 1-3 = 3, union 4 + 4 - 3 = 5 -> IoU 0.6 -> TP.
    # (1,10) lies on GT stuff (not void) -> FP.  Class 1: SQ 0.6, RQ 1/(1+0.5) = 2/3, PQ 0.4.
    c1 = r["per_class"][1]
    assert (c1["tp"], c1["fp"], c1["fn"]) == (1, 1, 0)
    assert (c1["pq"], c1["sq"], c1["rq"]) == pytest.approx((0.4, 0.6, 2 / 3))
    # Stuff 3: pred {0,5,6,7,8}, GT {4..9}: inter 4, union 5 + 6 - 4 = 7 -> IoU 4/7, TP; SQ = PQ = 4/7.
    assert r["per_class"][3]["sq"] == pytest.approx(4 / 7)
    assert (r["pq_things"], r["sq_things"], r["rq_things"]) == pytest.approx((0.4, 0.6, 2 / 3))
    assert (r["pq_stuff"], r["sq_stuff"], r["rq_stuff"]) == pytest.approx((4 / 7, 4 / 7, 1.0))
    assert r["pq"] == pytest.approx((0.4 + 4 / 7) / 2)
    assert r["sq"] == pytest.approx((0.6 + 4 / 7) / 2)   # 0.5857, while RQ is 0.8333
    assert r["rq"] == pytest.approx((2 / 3 + 1) / 2)


def test_gt_void_pixels_are_ignored():
    # GT px 0-2 thing 1 inst 1, px 3-5 void.  Pred thing 1 inst 4 on all 6 px.
    # Counting the void pixels would give IoU 3/6 = 0.5 (no match); they are removed -> IoU 1.
    r = pq([1] * 6, [4] * 6, [1, 1, 1, 0, 0, 0], [1, 1, 1, 0, 0, 0])
    assert r["per_class"][1]["tp"] == 1 and r["pq"] == pytest.approx(1.0)


def test_predicted_void_on_gt_is_left_out_of_union():
    # GT thing 1 inst 1 on 4 px; pred inst 4 on px 0-1, predicted void (class 0) on px 2-3.
    # union = |P| - |P∩GTvoid| + |G| - |Pvoid∩G| - |P∩G| = 2 - 0 + 4 - 2 - 2 = 2 -> IoU 2/2 = 1.
    r = pq([1, 1, 0, 0], [4, 4, 0, 0], [1, 1, 1, 1], [1, 1, 1, 1])
    assert r["per_class"][1]["tp"] == 1 and r["per_class"][1]["sq"] == pytest.approx(1.0)


@pytest.mark.parametrize("n_void, expect_fn", [(3, 0), (2, 1)])
def test_fn_exception_for_gt_mostly_under_predicted_void(n_void, expect_fn):
    # GT: px 0-3 thing 1 inst 1, px 4-7 stuff 3.  Pred: void on the first n_void px, stuff 3 after.
    # 3/4 > 50% predicted void -> no FN; 2/4 is not *more* than half -> FN.
    gs, gi = [1, 1, 1, 1, 3, 3, 3, 3], [1, 1, 1, 1, 0, 0, 0, 0]
    ps = [0] * n_void + [3] * (8 - n_void)
    r = pq(ps, [0] * 8, gs, gi)
    c1 = r["per_class"][1]
    assert (c1["tp"], c1["fp"], c1["fn"]) == (0, 0, expect_fn)
    # Class 1 is kept (present in GT) with an empty denominator or an FN: PQ 0 either way.
    assert c1["pq"] == 0.0


def test_fp_exception_and_class_filter_make_gt_void():
    # 1000 px.  GT: stuff 3 px 0-905, thing 1 inst 1 px 906-995 (90 px), thing 2 inst 1 px 996-999
    # (4 px = 0.4%).  Pred: stuff 3 px 0-905, thing 1 inst 1 px 906-994 (89), thing 1 inst 8 px 995-999.
    gs = blocks((3, 906), (1, 90), (2, 4))
    gi = blocks((0, 906), (1, 90), (1, 4))
    ps = blocks((3, 906), (1, 94))
    pi = blocks((0, 906), (1, 89), (8, 5))
    # threshold 0.005: class 2 (0.4% in GT, 0% in pred) is dropped, so its GT pixels become void.
    # (1,1): IoU 89/90 -> TP.  (1,8): 4 of its 5 px are on GT void (> 50%) -> not an FP.
    r = pq(ps, pi, gs, gi, t=0.005)
    assert sorted(r["per_class"]) == [1, 3]
    c1 = r["per_class"][1]
    assert (c1["tp"], c1["fp"], c1["fn"]) == (1, 0, 0)
    assert r["pq"] == pytest.approx((89 / 90 + 1) / 2)
    # threshold 0: class 2 is kept; its GT segment is under a predicted thing (not void) -> FN;
    # (1,8) is on no void any more -> FP.  PQ1 = (89/90) / (1 + 0.5), PQ2 = 0, PQ3 = 1.
    r = pq(ps, pi, gs, gi, t=0.0)
    assert (r["per_class"][1]["fp"], r["per_class"][2]["fn"]) == (1, 1)
    assert r["pq"] == pytest.approx(((89 / 90) / 1.5 + 0 + 1) / 3)


def test_robust_filter_drops_class_small_in_prediction_only():
    # 1000 px.  GT: stuff 3 px 0-499, stuff 4 px 500-999.  Pred: stuff 3 px 0-996, stuff 4 px 997-999.
    gs = blocks((3, 500), (4, 500))
    ps = blocks((3, 997), (4, 3))
    zeros = [0] * 1000
    # Panoptic Lifting's rule at 0.005: class 4 is 0.3% of the prediction -> dropped though it is
    # 50% of GT; its pixels become void on both sides.  Class 3: |P| 997, |P∩GTvoid| 497, |G| 500,
    # inter 500 -> union 500, IoU 1.
    r = pq(ps, zeros, gs, zeros, t=0.005, class_filter="pl")
    assert sorted(r["per_class"]) == [3] and r["pq"] == pytest.approx(1.0)
    # The headline (GT-only) rule keeps class 4 (50% of GT): the same numbers as threshold 0.
    r = pq(ps, zeros, gs, zeros, t=0.005)
    assert sorted(r["per_class"]) == [3, 4] and r["pq"] == pytest.approx((500 / 997 + 0) / 2)
    # 0: class 3 IoU 500/997 > 0.5 (TP); class 4 IoU 3/500 -> FN + FP, PQ 0.
    r = pq(ps, zeros, gs, zeros, t=0.0)
    assert r["pq"] == pytest.approx((500 / 997 + 0) / 2)
    assert r["pq_things"] == 0.0 and r["things"] == []   # empty group reports 0


def test_stuff_is_one_segment_per_class():
    # GT stuff 3 carries instance ids 1 / 2 (as ScanNet GT may); pred stuff 3 has id 5 then 6.
    # Stuff ignores ids, so both are one 4-px segment -> IoU 1.  (As things, each IoU would be <= 0.5.)
    r = pq([[3, 3], [3, 3]], [[5, 5], [6, 6]], [[3, 3], [3, 3]], [[1, 2], [1, 2]])
    assert r["per_class"][3]["tp"] == 1 and r["pq_stuff"] == pytest.approx(1.0)


def test_means_are_unweighted_over_classes():
    # Thing 1: two perfect instances (PQ 1).  Thing 2: GT instance missed, predicted as stuff 3 -> FN,
    # PQ 0.  Stuff 3 GT px 0-3, pred px 0-5: IoU 4/6 -> TP, PQ 2/3.
    # pq_things = (1 + 0)/2 = 0.5 (a per-segment average would give 2/3); pq = (1 + 0 + 2/3)/3.
    r = pq_row(pred="3 3 3 3 3   3   1:4 1:4 1:5 1:5",
               gt="3 3 3 3 2:1 2:1 1:1 1:1 1:2 1:2")
    assert r["pq_things"] == pytest.approx(0.5)
    assert r["pq_stuff"] == pytest.approx(2 / 3)
    assert r["pq"] == pytest.approx((1 + 0 + 2 / 3) / 3)


def test_torch_inputs_match_numpy():
    gs = [[1, 1, 3, 3], [1, 1, 3, 3]]
    gi = [[1, 1, 0, 0], [1, 1, 0, 0]]
    pi = [[1, 1, 0, 0], [2, 2, 0, 0]]
    r = panoptic_quality(torch.tensor(gs), torch.tensor(pi), torch.tensor(gs, dtype=torch.int32),
                         torch.tensor(gi), THINGS, STUFF, robust_threshold=0)
    assert r["pq"] == pytest.approx(0.5)


def test_rejects_overlapping_thing_stuff_ids_and_shape_mismatch():
    with pytest.raises(ValueError, match="disjoint"):
        panoptic_quality([1], [1], [1], [1], [1], [1])
    with pytest.raises(ValueError, match="identical shapes"):
        panoptic_quality([1, 1], [1], [1], [1], [1], [3])


# ------------------------------------------------------------------------------------- mIoU/mAcc

def test_semantic_confusion_matrix():
    # GT [1,1,1,1,2,2,2,0,0], pred [1,1,2,0,2,2,1,3,3]; the two GT-void pixels are removed, so
    # class 3 (predicted only there) has no pixels and is skipped.
    # Class 1: TP 2, FN 2 (one ->2, one ->void), FP 1 -> IoU 2/5 = 0.4, acc 2/4 = 0.5.
    # Class 2: TP 2, FN 1, FP 1 -> IoU 2/4 = 0.5, acc 2/3.
    r = semantic_metrics(np.array([1, 1, 2, 0, 2, 2, 1, 3, 3]), np.array([1, 1, 1, 1, 2, 2, 2, 0, 0]), 4)
    assert r["classes"] == [1, 2]
    assert r["iou"] == pytest.approx({1: 0.4, 2: 0.5})
    assert r["acc"] == pytest.approx({1: 0.5, 2: 2 / 3})
    assert r["miou"] == pytest.approx(0.45)
    assert r["macc"] == pytest.approx(7 / 12)


def test_semantic_prediction_only_class():
    # GT all class 1, pred class 3 on one pixel.  Class 1: IoU 3/4, acc 3/4.  Class 3: IoU 0; its
    # accuracy has no GT pixels and is left out of mAcc.  Class 2 absent everywhere: skipped.
    r = semantic_metrics([1, 1, 1, 3], [1, 1, 1, 1], 4)
    assert r["miou"] == pytest.approx(0.375) and r["macc"] == pytest.approx(0.75)


def test_semantic_robust_drops_classes_small_in_both():
    # 1000 px.  GT: 1 on px 0-895, 3 on 896-995 (10%), 2 on 996-999 (0.4%).
    # Pred: 1 on px 0-996 (covers all of class 3), 2 on 997-999 (0.3%).
    gs = blocks((1, 896), (3, 100), (2, 4))
    ps = blocks((1, 997), (2, 3))
    # Class 1: TP 896, FP 101, FN 0 -> IoU 896/997, acc 1.  Class 2: TP 3, FN 1 -> IoU 3/4, acc 3/4.
    # Class 3: TP 0 -> IoU 0, acc 0.
    r = semantic_metrics(ps, gs, 4)
    assert r["miou"] == pytest.approx((896 / 997 + 0.75 + 0) / 3)
    assert r["macc"] == pytest.approx((1 + 0.75 + 0) / 3)
    # Robust: class 2 is under 0.5% in both -> dropped; class 3 is 0% in pred but 10% in GT -> kept.
    r = semantic_metrics(ps, gs, 4, robust=True)
    assert r["classes"] == [1, 3]
    assert r["miou"] == pytest.approx((896 / 997 + 0) / 2)
    assert r["macc"] == pytest.approx(0.5)


# ------------------------------------------------------------------------------------ mCov/mWCov

def test_instance_coverage_two_instances():
    gs = [[1, 1, 1, 1, 3, 3], [1, 1, 1, 1, 3, 0]]
    gi = [[5, 5, 5, 5, 0, 0], [5, 5, 9, 9, 0, 0]]
    pi = [[0, 0, 0, 0, 7, 0], [7, 7, 8, 8, 8, 8]]
    # After removing the GT-void pixel (frame 1, px 5): |pred 7| = 3, |pred 8| = 3.
    # GT 5 (6 px): largest overlap is id 0 (4 px), excluded -> id 7 (2 px): IoU 2/(6+3-2) = 2/7.
    # GT 9 (2 px): id 8 (2 px): IoU 2/(2+3-2) = 2/3.
    # mCov = (2/7 + 2/3)/2 = 10/21;  mWCov = (6·2/7 + 2·2/3)/8 = 8/21.
    r = instance_coverage(np.array(pi), np.array(gs), np.array(gi), thing_ids=[1, 2])
    assert r["coverage"] == pytest.approx({5: 2 / 7, 9: 2 / 3})
    assert r["mcov"] == pytest.approx(10 / 21)
    assert r["mwcov"] == pytest.approx(8 / 21)


def test_instance_coverage_uncovered_and_empty():
    # GT instance covered only by id 0 -> coverage 0.  No thing instance at all -> 0.
    assert instance_coverage([0, 0], [1, 1], [3, 3], [1])["mcov"] == 0.0
    assert instance_coverage([1, 1], [3, 3], [0, 0], [1]) == {"mcov": 0.0, "mwcov": 0.0, "coverage": {}}


# ----------------------------------------------------------------------------------- all at once

def test_evaluate_panoptic_flat_keys():
    classes = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "chair", True),
                          ClassInfo(2, "table", True), ClassInfo(3, "wall", False)))
    gs = np.array([[1, 1, 3, 3], [2, 2, 3, 3]])
    gi = np.array([[4, 4, 0, 0], [6, 6, 0, 0]])
    r = evaluate_panoptic(gs, gi, gs, gi, classes)
    assert set(r) == set(METRIC_KEYS)
    assert all(isinstance(v, float) and v == pytest.approx(1.0) for v in r.values())


def test_vectorised_at_scale():
    # A ScanNet-sized case (8 frames of 480x640, 2.5M px, ~1200 GT instances) must score at
    # all: per-pixel Python loops would take minutes here. No timed assertion (the machine is
    # shared); benchmarks print speed.
    rng = np.random.default_rng(0)
    f, h, w = 8, 480, 640
    gs = rng.integers(0, 21, (f, h, w)).astype(np.int32)
    # Realistic GT ids: unique per thing instance across classes, 0 on stuff.
    gi = np.where((gs > 0) & (gs <= 12), gs * 100 + rng.integers(1, 100, (f, h, w)), 0)
    classes = ClassTable(tuple(ClassInfo(i, "void" if i == 0 else f"c{i}", 0 < i <= 12)
                               for i in range(21)))
    r = evaluate_panoptic(gs, gi, gs, gi, classes)
    assert r["pq"] == pytest.approx(1.0) and r["mcov"] == pytest.approx(1.0)
