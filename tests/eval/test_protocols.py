"""The named scoring protocols (psplat/eval/protocols): the PanopticRecon++ rules against a literal
loop-based re-statement of its reference script (tests/eval/panopticrecon_reference.py), and hand-made
scenes whose value under every protocol is worked out by hand in the comments.

Rows of pixels are written as class[:instance] tokens (no instance = 0), as in test_metrics.py.
"""

import json

import numpy as np
import pytest
from PIL import Image

from psplat.data.classes import ClassInfo, ClassTable
from psplat.eval import write_export
from psplat.eval.cli import main
from psplat.eval.protocols import (KEYS, PROTOCOLS, LabelMap, panopticrecon, panopticrecon_metrics, prefix,
                                   prefixed, score, unprefixed)
from psplat.eval.protocols.label_map import LabelRow
from tests.eval import panopticrecon_reference as reference


def table(*spec):
    """("wall", False), ("chair", True), ... -> ClassTable with void 0 first."""
    return ClassTable((ClassInfo(0, "void", False),) + tuple(ClassInfo(i + 1, n, t) for i, (n, t) in enumerate(spec)))


WALL_CHAIR = table(("wall", False), ("chair", True))


def blocks(*runs):
    """("1:0", 40), ("2:5", 28), ... -> one frame [1, 1, N] of (semantic, instance)."""
    toks = [t for t, n in runs for _ in range(n)]
    sem = np.array([int(t.split(":")[0]) for t in toks])
    inst = np.array([int(t.split(":")[1]) if ":" in t else 0 for t in toks])
    return sem.reshape(1, 1, -1), inst.reshape(1, 1, -1)


def all_protocols(pred, gt, classes):
    (ps, pi), (gs, gi) = pred, gt
    out = {p: score(p, ps, pi, gs, gi, classes) for p in PROTOCOLS}
    out["panopticrecon_pp"] = score("panopticrecon", ps, pi, gs, gi, classes, variant="scannetpp")
    return out


def check(got: dict, expected: dict):
    for proto, values in expected.items():
        for k, v in values.items():
            assert got[proto][k] == pytest.approx(v, abs=1e-12), (proto, k)


# ------------------------------------------------------------------------------ hand-made cases

def test_one_object_split_into_three_fragments():
    # GT: wall 40 px (stuff, id 0), one chair (id 1) of 60 px.  Prediction: the wall exact; the
    # chair in three fragments 5, 6, 7 of 28, 20, 12 px: IoUs 28/60 = 7/15, 1/3, 1/5.
    gt = blocks(("1:0", 40), ("2:1", 60))
    pred = blocks(("1:0", 40), ("2:5", 28), ("2:6", 20), ("2:7", 12))
    got = all_protocols(pred, gt, WALL_CHAIR)
    # psplat / PL: no IoU > 0.5 -> chair TP 0, FP 3, FN 1 -> PQ 0; wall PQ 1 -> mean 0.5 (SQ, RQ too).
    # mCov: the chair's largest overlap is id 5 -> 28/60.
    # PR ScanNet (> 0.1): three TPs, ΣIoU = 60/60 = 1, no FP/FN -> chair PQ 1/3, SQ 1/3, RQ 1;
    #   mean over wall and chair: PQ = SQ = (1 + 1/3)/2 = 2/3, RQ = 1 (RQ 100 from a split object).
    # PR ScanNet++ (> 0.3): TPs 7/15 and 1/3, the 12 px fragment FP -> ΣIoU 0.8, D = 2 + 0.5:
    #   chair PQ 0.32, SQ 0.4, RQ 0.8 -> PQ 0.66, SQ 0.7, RQ 0.9.
    check(got, {
        "psplat": {"pq": 0.5, "sq": 0.5, "rq": 0.5, "miou": 1.0, "mcov": 7 / 15, "mwcov": 7 / 15},
        "panoptic_lifting": {"pq": 0.5, "sq": 0.5, "rq": 0.5, "miou": 1.0},
        "panopticrecon": {"pq": 2 / 3, "sq": 2 / 3, "rq": 1.0, "miou": 1.0, "macc": 1.0, "mcov": 7 / 15},
        "panopticrecon_pp": {"pq": 0.66, "sq": 0.7, "rq": 0.9, "mcov": 7 / 15},
    })


def test_one_prediction_covering_two_objects():
    # GT: wall 40, chair A (id 1) 40 px, chair B (id 2) 20 px.  Prediction: wall exact, one chair id 5
    # over both (60 px): IoU with A 40/60 = 2/3, with B 20/60 = 1/3.
    gt = blocks(("1:0", 40), ("2:1", 40), ("2:2", 20))
    pred = blocks(("1:0", 40), ("2:5", 60))
    got = all_protocols(pred, gt, WALL_CHAIR)
    # psplat / PL: A is a TP (2/3), B is FN -> chair PQ (2/3)/1.5 = 4/9, SQ 2/3, RQ 2/3;
    #   means with the wall: PQ 13/18, SQ 5/6, RQ 5/6.  mCov (2/3 + 1/3)/2 = 1/2,
    #   mWCov (40·2/3 + 20·1/3)/60 = 5/9.
    # PR (both variants, 1/3 > 0.3): two TPs, ΣIoU 1 -> chair PQ 1/2, SQ 1/2, RQ 1 ->
    #   PQ = SQ = 3/4, RQ 1.  Coverage as psplat.
    check(got, {
        "psplat": {"pq": 13 / 18, "sq": 5 / 6, "rq": 5 / 6, "mcov": 0.5, "mwcov": 5 / 9},
        "panoptic_lifting": {"pq": 13 / 18, "sq": 5 / 6, "rq": 5 / 6},
        "panopticrecon": {"pq": 0.75, "sq": 0.75, "rq": 1.0, "mcov": 0.5, "mwcov": 5 / 9},
        "panopticrecon_pp": {"pq": 0.75, "sq": 0.75, "rq": 1.0},
    })


def test_a_thin_class_under_half_a_percent():
    classes = table(("wall", False), ("floor", False), ("box", True))
    # 1000 px: GT wall 597, floor 400, one box (id 1) of 3 px = 0.3 %.  The prediction paints the
    # box as wall (wall 600 px) and has no instance anywhere.
    gt = blocks(("1:0", 597), ("3:1", 3), ("2:0", 400))
    pred = blocks(("1:0", 600), ("2:0", 400))
    got = all_protocols(pred, gt, classes)
    # psplat: the box is under 0.5 % of the GT -> dropped, its pixels void; the wall's 3 px on them
    #   do not count: IoU 597/597 = 1, floor 1 -> PQ = SQ = RQ = 1.  mIoU pools every class with
    #   pixels: wall 597/600, floor 1, box 0 -> 1.995/3; mAcc (1 + 1 + 0)/3.  mCov: box uncovered -> 0.
    # PL: same PQ (box absent from the prediction, under 0.5 % in GT); its robust mIoU drops the box
    #   (under 0.5 % in both): (0.995 + 1)/2, mAcc 1.
    # PR: no filter: box FN -> 0; wall IoU 597/600 (its 3 px lie on the box, not on void) TP ->
    #   PQ = SQ = (0.995 + 1 + 0)/3, RQ 2/3; mIoU 1.995/3, mAcc 2/3; mCov 0.
    check(got, {
        "psplat": {"pq": 1.0, "sq": 1.0, "rq": 1.0, "miou": 1.995 / 3, "macc": 2 / 3, "mcov": 0.0},
        "panoptic_lifting": {"pq": 1.0, "rq": 1.0, "miou": 1.995 / 2, "macc": 1.0},
        "panopticrecon": {"pq": 1.995 / 3, "sq": 1.995 / 3, "rq": 2 / 3, "miou": 1.995 / 3, "macc": 2 / 3,
                          "mcov": 0.0},
        "panopticrecon_pp": {"pq": 1.995 / 3, "rq": 2 / 3},
    })


def test_a_prediction_on_void():
    # GT: wall 50, chair (id 1) 30, void 20.  Prediction: on the wall, wall 42 + chair id 9 on 8 px;
    # on the chair, chair id 1; on the void, chair id 1 on 8 px and chair id 9 on 12 px.
    # So id 1 = 38 px (8 on void), id 9 = 20 px (12 on void, 8 on the wall).
    gt = blocks(("1:0", 50), ("2:1", 30), ("0:0", 20))
    pred = blocks(("1:0", 42), ("2:9", 8), ("2:1", 30), ("2:1", 8), ("2:9", 12))
    got = all_protocols(pred, gt, WALL_CHAIR)
    # psplat / PL drop GT-void pixels first: id 1 = 30 px -> chair TP IoU 1; id 9 = 8 px on the wall
    #   -> FP; wall 42/50 TP.  chair PQ 1/1.5, SQ 1, RQ 2/3 -> PQ (0.84 + 2/3)/2, SQ 0.92, RQ 5/6.
    #   mIoU: wall 0.84, chair 30/38 (8 px predicted on the wall) -> (0.84 + 30/38)/2, mAcc 0.92.
    #   mCov: id 1 covers the chair, 30 px left -> 1.
    # PR keeps every pixel: id 1 vs chair: union 38 + 30 - 30 - 8 (on GT void) = 30 -> IoU 1 TP;
    #   id 9 unmatched, 12/20 > 1/2 on GT void -> ignored (no FP).  wall 0.84 -> PQ = SQ = 0.92, RQ 1.
    #   mIoU / mAcc: only GT-labelled pixels -> as psplat.  mCov: id 1's whole mask is 38 px -> 30/38.
    check(got, {
        "psplat": {"pq": (0.84 + 2 / 3) / 2, "sq": 0.92, "rq": 5 / 6, "miou": (0.84 + 30 / 38) / 2,
                   "macc": 0.92, "mcov": 1.0},
        "panoptic_lifting": {"pq": (0.84 + 2 / 3) / 2, "sq": 0.92, "rq": 5 / 6},
        "panopticrecon": {"pq": 0.92, "sq": 0.92, "rq": 1.0, "miou": (0.84 + 30 / 38) / 2, "macc": 0.92,
                          "mcov": 30 / 38, "mwcov": 30 / 38},
        "panopticrecon_pp": {"pq": 0.92, "rq": 1.0},
    })


def test_semantics_per_frame_against_pooled():
    classes = table(("wall", False), ("floor", False))
    # Two 10 px frames.  Frame 0: GT wall 1 + floor 9, predicted exactly.  Frame 1: GT wall 9 +
    # floor 1, predicted floor everywhere.
    gs = np.array([[[1] * 1 + [2] * 9], [[1] * 9 + [2] * 1]])
    ps = np.array([[[1] * 1 + [2] * 9], [[2] * 10]])
    zero = np.zeros_like(gs)
    ours = score("psplat", ps, zero, gs, zero, classes)
    pr = score("panopticrecon", ps, zero, gs, zero, classes)
    # pooled (psplat): wall 1/10, floor 10/19 (19 predicted, 10 true); mAcc (0.1 + 1)/2.
    assert ours["miou"] == pytest.approx((0.1 + 10 / 19) / 2) and ours["macc"] == pytest.approx(0.55)
    # per frame (PR): wall (1 + 0)/2, floor (1 + 1/10)/2 -> mIoU 0.525; accuracy wall (1 + 0)/2,
    # floor 1 -> mAcc 0.75.
    assert pr["miou"] == pytest.approx(0.525) and pr["macc"] == pytest.approx(0.75)


def test_panopticrecon_rules_of_segments():
    classes = table(("wall", False), ("chair", True), ("lamp", True))
    lm = LabelMap((LabelRow(1, "", "wall", 1, 0, 1), LabelRow(2, "", "chair", 2, 1, 1),
                   LabelRow(3, "", "lamp", 3, 1, 0)))  # lamp is not evaluated
    # GT: wall split into ids 4 and 5 (merged into one stuff segment), chair id 1 of 10 px, a lamp id 2.
    gt = blocks(("1:4", 10), ("1:5", 10), ("2:1", 10), ("3:2", 5))
    # Prediction: wall as one id 7 (20 px), chair id 8 = 6 chair px + 4 lamp px (majority chair, so
    # a chair of 10 px), lamp id 9 -> its majority is not evaluated -> void.
    pred = blocks(("1:7", 20), ("2:8", 6), ("3:8", 4), ("3:9", 5))
    m = panopticrecon.score(*pred, *gt, lm, "scannet")
    # wall: merged GT 20 px vs 20 px -> IoU 1.  chair: id 8 (10 px) vs GT chair (10 px), overlap 10 -> 1.
    # lamp is in no mean.  PQ = SQ = RQ = 1; the per-class table has only the evaluated labels.
    assert (m["pq"], m["sq"], m["rq"]) == pytest.approx((1, 1, 1))
    assert sorted(m["per_class"]) == [1, 2] and m["per_class"][1]["tp"] == 1
    # mIoU per frame on GT-evaluated pixels (30): wall 1; chair: 6 TP, GT 10, predicted 6 -> 0.6.
    assert m["miou"] == pytest.approx(0.8) and m["macc"] == pytest.approx(0.8)
    # mCov: only GT thing instances whose majority is an evaluated thing (chair id 1): id 8 covers it,
    # the raw id's mask is 10 px -> 1.
    assert m["coverage"] == {1: 1.0}


# ------------------------------------------------------------------------ against the reference

def _random_case(rng):
    f, h, w = rng.integers(1, 4), rng.integers(2, 9), rng.integers(2, 9)
    nc = int(rng.integers(2, 7))
    rows = [(idx, int(rng.integers(1, nc + 1)), int(rng.integers(0, 2)), int(rng.random() < 0.8))
            for idx in range(1, nc + 3)]
    if not any(r[3] for r in rows):
        rows[0] = rows[0][:3] + (1,)
    maps = (rng.integers(0, nc + 2, (f, h, w)), rng.integers(0, 6, (f, h, w)),
            rng.integers(0, nc + 5, (f, h, w)), rng.integers(0, 5, (f, h, w)))
    return rows, maps


@pytest.mark.parametrize("variant", ["scannet", "scannetpp"])
def test_random_cases_equal_the_literal_reference(variant):
    rng = np.random.default_rng(29 if variant == "scannet" else 30)
    for _ in range(150):
        rows, (ps, pi, gs, gi) = _random_case(rng)
        lm = LabelMap(tuple(LabelRow(a, "", "c", b, c, d) for a, b, c, d in rows))
        v = panopticrecon.VARIANTS[variant]
        # small GT ids, so that the ScanNet++ rule (ids above a cap become 0) is exercised too
        v = panopticrecon.Variant(variant, v.tp_iou, (ps.shape[2], ps.shape[1]), 1,
                                  None if v.max_gt_instance is None else 3)
        got = panopticrecon.score(ps, pi, gs, gi, lm, v, size="none")
        want = reference.evaluate(ps, pi, gs, gi, rows, tp_iou=v.tp_iou, max_gt_instance=v.max_gt_instance)
        for k in want:
            assert got[k] == pytest.approx(want[k], abs=1e-4), k


def _structured_case(rng):
    """Rectangles of objects over stuff, and a prediction made from them: ids renamed, objects split,
    merged, shifted, relabelled and painted on void, so that every rule sees true positives too."""
    f, h, w = 3, 18, 24
    gs = np.zeros((f, h, w), int)
    gi = np.zeros((f, h, w), int)
    gs[:, : h // 2], gs[:, h // 2:] = 1, 2  # wall above floor (stuff), instances 1 and 2 or none
    gi[:, : h // 2], gi[:, h // 2:] = (1, 2) if rng.random() < 0.5 else (0, 0)
    for k in range(int(rng.integers(2, 7))):
        y, x = rng.integers(0, h - 3), rng.integers(0, w - 3)
        dy, dx = rng.integers(2, 9), rng.integers(2, 9)
        frames = rng.random(f) < 0.7
        gs[frames, y:y + dy, x:x + dx] = rng.integers(3, 6)  # things 3, 4; 5 is not evaluated
        gi[frames, y:y + dy, x:x + dx] = 10 + k
    gs[:, :, :2] = 0  # a void margin
    ps, pi = gs.copy(), gi * 3 + 1  # renamed ids
    for k in np.unique(gi[gi >= 10]):
        r = rng.random()
        if r < 0.25:  # split: one half gets another id
            m = (gi == k) & (np.arange(w) % 2 == 0)
            pi[m] = 500 + k
        elif r < 0.4:  # relabel part of it
            m = (gi == k) & (np.arange(h)[:, None] < h // 3)
            ps[m] = 3 + (ps[m] - 2) % 3
    if rng.random() < 0.5:  # two objects merged into one id
        a, b = np.unique(pi[gi >= 10])[:2] if np.unique(pi[gi >= 10]).size > 1 else (0, 0)
        pi[pi == b] = a
    shift = int(rng.integers(0, 3))
    ps, pi = np.roll(ps, shift, axis=2), np.roll(pi, shift, axis=2)
    ps[:, :, :2] = np.where(rng.random((f, h, 2)) < 0.5, 3, ps[:, :, :2])  # things painted on void
    rows = [(1, 1, 0, 1), (2, 2, 0, 1), (3, 3, 1, 1), (4, 4, 1, 1), (5, 5, 1, 0)]
    return rows, (ps, pi, gs, gi)


@pytest.mark.parametrize("variant", ["scannet", "scannetpp"])
def test_structured_cases_equal_the_literal_reference(variant):
    rng = np.random.default_rng(7)
    v = panopticrecon.VARIANTS[variant]
    tps = 0
    for _ in range(25):
        rows, (ps, pi, gs, gi) = _structured_case(rng)
        lm = LabelMap(tuple(LabelRow(a, "", "c", b, c, d) for a, b, c, d in rows))
        got = panopticrecon.score(ps, pi, gs, gi, lm, variant, size="none")
        want = reference.evaluate(ps, pi, gs, gi, rows, tp_iou=v.tp_iou, max_gt_instance=v.max_gt_instance)
        for k in want:
            assert got[k] == pytest.approx(want[k], abs=1e-4), k
        tps += sum(c["tp"] for c in got["per_class"].values())
    assert tps > 50  # the cases do exercise matching


def test_reference_size_resizes_like_pil_and_equals_the_reference():
    rng = np.random.default_rng(3)
    # Native ScanNet++ frames are 1168 x 779: a cut of that geometry keeps the odd 779 -> 194 scale.
    for (w, h), (tw, th) in (((40, 31), (10, 7)), ((1168, 779), (292, 194)), ((13, 9), (20, 17))):
        maps = rng.integers(0, 70000, (2, h, w))
        got = panopticrecon.resize_nearest(maps, (tw, th))
        want = np.stack([np.asarray(Image.fromarray(m.astype(np.int32)).resize((tw, th), Image.NEAREST))
                         for m in maps])
        assert np.array_equal(got, want)
    rows = [(1, 1, 0, 1), (2, 2, 1, 1), (3, 3, 1, 1)]
    lm = LabelMap(tuple(LabelRow(a, "", "c", b, c, d) for a, b, c, d in rows))
    ps, pi, gs, gi = rng.integers(0, 4, (4, 2, 31, 40))
    v = panopticrecon.Variant("scannet", 0.1, (40, 31), factor=4)
    got = panopticrecon.score(ps, pi, gs, gi, lm, v, size="auto")  # frames at the native size -> /4
    assert got["size"] == (10, 7)
    want = reference.evaluate(ps, pi, gs, gi, rows, tp_iou=0.1, size=(10, 7))
    for k in want:
        assert got[k] == pytest.approx(want[k], abs=1e-4), k


def test_scoring_size_modes():
    v = panopticrecon.VARIANTS["scannet"]
    assert panopticrecon.scoring_size(v, (1296, 968)) == (324, 242)
    assert panopticrecon.scoring_size(v, (160, 120)) is None  # auto: other sizes are not stretched
    assert panopticrecon.scoring_size(v, (160, 120), "reference") == (324, 242)
    assert panopticrecon.scoring_size(v, (1296, 968), "none") is None
    assert panopticrecon.VARIANTS["scannetpp"].reference_size == (292, 194)
    with pytest.raises(ValueError, match="size must be one of"):
        panopticrecon.scoring_size(v, (1, 1), "half")
    with pytest.raises(ValueError, match="variant must be one of"):
        panopticrecon.variant_of("replica")


# ------------------------------------------------------------------------------- label maps

def test_label_map_reads_the_reference_csv_layout(tmp_path):
    # The reference's own files pad numbers with spaces and may end without a newline.
    p = tmp_path / "scene_map.csv"
    p.write_text("idx,nyu40,class,label,thing,evaluated\n1,1,wall, 5, 0, 1\n2,5,chair, 2, 1, 1\n"
                 "39,18,couch, 3, 1, 1\n101,40,telephone, 6, 0, 0")
    lm = LabelMap.read(p)
    assert lm.evaluated.tolist() == [2, 3, 5]
    assert lm.thing_flags() == {5: 0, 2: 1, 3: 1, 6: 0}
    # GT ids map through idx -> label; ids without a row (and beyond the table) are void.
    assert lm.remap_gt(np.array([0, 1, 2, 3, 39, 101, 500])).tolist() == [0, 5, 2, 0, 3, 6, 0]


def test_label_map_errors_name_the_file(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("idx,class,label,thing\n1,wall,1,0\n")
    with pytest.raises(ValueError, match=r"m\.csv.*evaluated"):
        LabelMap.read(p)
    p.write_text("idx,class,label,thing,evaluated\n1,wall,one,0,1\n")
    with pytest.raises(ValueError, match=r"m\.csv, line 2"):
        LabelMap.read(p)
    p.write_text("idx,class,label,thing,evaluated\n1,wall,1,0,0\n")
    with pytest.raises(ValueError, match="no row has evaluated == 1"):
        LabelMap.read(p)
    with pytest.raises(FileNotFoundError, match="label map not found"):
        LabelMap.read(tmp_path / "none.csv")


def test_default_label_map_from_classes_round_trips(tmp_path):
    classes = table(("wall", False), ("chair", True))
    lm = LabelMap.from_classes(classes)
    assert [(r.idx, r.label, r.thing, r.evaluated) for r in lm.rows] == [(1, 1, 0, 1), (2, 2, 1, 1)]
    back = LabelMap.read(lm.write(tmp_path / "label_map.csv"))
    assert back.rows == lm.rows


# --------------------------------------------------------------------------- keys and the CLI

def test_prefixes_and_the_training_hook():
    assert prefix("psplat") == "test/" and prefix("panopticrecon", "pseudo") == "pseudo/panopticrecon/"
    assert prefix("panoptic_lifting", "") == "panoptic_lifting/" and prefix("psplat", "") == ""
    gt = blocks(("1:0", 40), ("2:1", 60))
    pred = blocks(("1:0", 40), ("2:5", 28), ("2:6", 20), ("2:7", 12))
    hook = panopticrecon_metrics(*pred, *gt, WALL_CHAIR)
    assert set(hook) == {f"test/panopticrecon/{k}" for k in KEYS["panopticrecon"]}
    assert hook["test/panopticrecon/rq"] == 1.0  # as in the three-fragment case
    tally = panopticrecon.PanopticReconTally(LabelMap.from_classes(WALL_CHAIR))
    tally.add(*(m[0] for m in (*pred, *gt)))
    assert tally.metrics("pseudo") == {k.replace("test/", "pseudo/"): v for k, v in hook.items()}
    merged = {**prefixed("psplat", {"pq": 0.5}), **hook}
    assert unprefixed("psplat", merged) == {"pq": 0.5}
    assert unprefixed("panopticrecon", merged)["pq"] == pytest.approx(2 / 3)
    with pytest.raises(ValueError, match="unknown scoring protocol"):
        score("pl", *pred, *gt, WALL_CHAIR)


def _export(tmp_path):
    # The three-fragment scene as a two-frame export (the same frame twice: ids are scene-level).
    (gs, gi), (ps, pi) = blocks(("1:0", 40), ("2:1", 60)), blocks(("1:0", 40), ("2:5", 28), ("2:6", 20), ("2:7", 12))
    two = [np.concatenate([m, m]).reshape(2, 10, 10) for m in (ps, pi, gs, gi)]
    return write_export(tmp_path / "exp", ["0", "1"], *two, WALL_CHAIR)


def test_cli_all_protocols_one_table(tmp_path, capsys):
    exp = _export(tmp_path)
    assert main([str(exp), "--protocol", "all", "--json", str(tmp_path / "m.json")]) == 0
    out = capsys.readouterr().out
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.strip().strip("|").split("|")]
            for line in out.splitlines() if line.startswith("| ")}
    assert rows["protocol"][:4] == ["protocol", "PQ", "SQ", "RQ"]
    assert rows["psplat"][1:4] == ["50.00", "50.00", "50.00"]
    assert rows["panopticrecon"][1:4] == ["66.67", "66.67", "100.00"]
    assert rows["panoptic_lifting"][6] == "-"  # Panoptic Lifting reports no coverage
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["protocols"] == list(PROTOCOLS) and m["settings"]["tp_iou"] == 0.1
    assert m["metrics"]["pq"] == 0.5 and m["metrics"]["panopticrecon/rq"] == 1.0
    assert m["metrics"]["panoptic_lifting/pq"] == 0.5
    # the default label map was written beside the export, and is read back next time
    assert (exp / "label_map.csv").is_file()
    assert "label map" in out and "written from classes.json" in out


def test_cli_variant_and_label_map_options(tmp_path, capsys):
    exp = _export(tmp_path)
    assert main([str(exp), "--protocol", "panopticrecon", "--variant", "scannetpp",
                 "--json", str(tmp_path / "m.json")]) == 0
    assert json.loads((tmp_path / "m.json").read_text())["metrics"]["panopticrecon/pq"] == pytest.approx(0.66)
    # a label map that scores only the chair: PQ = the chair's 0.32 (ScanNet++)
    lm = tmp_path / "chair.csv"
    lm.write_text("idx,nyu40,class,label,thing,evaluated\n1,,wall,1,0,0\n2,,chair,2,1,1\n")
    assert main([str(exp), "--protocol", "panopticrecon", "--variant", "scannetpp", "--label-map", str(lm),
                 "--json", str(tmp_path / "m.json")]) == 0
    assert json.loads((tmp_path / "m.json").read_text())["metrics"]["panopticrecon/pq"] == pytest.approx(0.32)
    capsys.readouterr()
    assert main([str(exp), "--protocol", "panopticrecon", "--label-map", str(tmp_path / "no.csv")]) == 2
    assert "label map not found" in capsys.readouterr().err


def test_protocol_table_from_metrics_json_keys():
    from psplat.eval import format_protocol_table, format_summary

    m = {"test/pq": 0.5, "test/miou": 1.0, "test/pq_pl": 0.5, "test/panopticrecon/pq": 2 / 3,
         "test/panopticrecon/rq": 1.0, "pseudo/pq": 0.1}
    lines = format_protocol_table(m).splitlines()
    cells = [[c.strip() for c in line.strip().strip("|").split("|")] for line in lines]
    assert cells[0][:4] == ["protocol", "PQ", "SQ", "RQ"]
    assert cells[2][:4] == ["psplat", "50.00", "-", "-"] and cells[3][:4] == ["panopticrecon", "66.67", "-", "100.00"]
    assert len(cells) == 4  # no panoptic_lifting row: none of its prefixed keys are there
    assert "| panopticrecon |" in format_summary(m)
    assert "| protocol" not in format_summary({"test/pq": 0.5})  # one protocol: no extra table


def test_tally_frame_by_frame_equals_the_stack_and_voids_segments_like_the_maps():
    rng = np.random.default_rng(11)
    for _ in range(10):
        rows, (ps, pi, gs, gi) = _structured_case(rng)
        lm = LabelMap(tuple(LabelRow(a, "", "c", b, c, d) for a, b, c, d in rows))
        tally = panopticrecon.PanopticReconTally(lm, "scannet", size="none")
        for f in range(ps.shape[0]):
            tally.add(ps[f], pi[f], gs[f], gi[f])
        stacked = panopticrecon.score(ps, pi, gs, gi, lm, "scannet", size="none")
        got = tally.evaluate()
        for k in panopticrecon.KEYS:
            assert got[k] == pytest.approx(stacked[k], abs=1e-12), k
        # void two predicted (label, id) segments after the fact == scoring maps where they are void
        segs = np.unique(np.stack([ps.reshape(-1), pi.reshape(-1)], 1), axis=0)[[0, -1]]
        hit = np.zeros(ps.shape, bool)
        for c, i in segs:
            hit |= (ps == c) & (pi == i)
        want = reference.evaluate(np.where(hit, 0, ps), np.where(hit, 0, pi), gs, gi, rows, tp_iou=0.1)
        got = tally.with_void_segments(segs).evaluate()
        for k in want:
            assert got[k] == pytest.approx(want[k], abs=1e-4), k


def test_tally_wide_id_ranges_and_one_size_per_scene(monkeypatch):
    monkeypatch.setattr(panopticrecon, "_KEY_LIMIT", 1.0)  # force the sorted path of wide-ranged frames
    rows = [(1, 1, 0, 1), (2, 2, 1, 1)]
    lm = LabelMap(tuple(LabelRow(a, "", "c", b, c, d) for a, b, c, d in rows))
    rng = np.random.default_rng(5)
    # every pixel its own ids, scored through the sorted path
    ps, gs = rng.integers(0, 3, (2, 40, 40)), rng.integers(0, 3, (2, 40, 40))
    pi, gi = (rng.permutation(3200).reshape(2, 40, 40) * 7 + 1 for _ in range(2))
    got = panopticrecon.score(ps, pi, gs, gi, lm, "scannet", size="none")
    want = reference.evaluate(ps, pi, gs, gi, rows, tp_iou=0.1)
    for k in want:
        assert got[k] == pytest.approx(want[k], abs=1e-4), k
    tally = panopticrecon.PanopticReconTally(lm, "scannet", size="none")
    tally.add(ps[0], pi[0], gs[0], gi[0])
    with pytest.raises(ValueError, match="one size"):
        tally.add(ps[0, :20], pi[0, :20], gs[0, :20], gi[0, :20])
