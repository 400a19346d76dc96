"""Mask2Former -> 21 ScanNet classes on hand-made class and mask logits."""

import math

import pytest
import torch

from psplat.masks.reduction import coco_reduction, kept_queries, reduce_class_probabilities, reduced_panoptic
from psplat.masks.vocab import read_table, vocabulary_from_config

# A toy table: 4 "COCO" classes -> reduced ids: 0 -> 1 (wall, stuff), 1 -> 2 (chair, thing),
# 2 -> 2 (chair too), 3 -> suppressed. Reduced: 0 void, 1 wall, 2 chair.
TOY = torch.tensor([1, 2, 2, -1])
THING = [False, False, True]
BIG = 20.0  # a logit that makes a softmax one-hot up to e^-20


def _logits(rows):
    return torch.tensor(rows, dtype=torch.float)


def test_probabilities_of_one_reduced_class_are_summed_and_suppressed_get_zero():
    logits = _logits([[0.0, math.log(2), math.log(3), 5.0]])
    # suppressed class 3 removed before the softmax: p = (1, 2, 3) / 6
    out = reduce_class_probabilities(logits, TOY, 3)
    assert out.tolist()[0] == pytest.approx([0.0, 1 / 6, 5 / 6])


def test_a_suppressed_class_is_never_chosen():
    # COCO softmax (with no-object last): the suppressed class 3 is the best, p > 0.8, so the
    # query passes the first threshold; after suppression chair (1 + 2) wins, with p = 1.
    cls = _logits([[-BIG, 0.0, 0.0, BIG, -BIG]])
    mask = torch.full((1, 2, 2), BIG)
    sem, inst = reduced_panoptic(cls, mask, TOY, THING)
    assert sem.tolist() == [[2, 2], [2, 2]] and inst.tolist() == [[1, 1], [1, 1]]


def test_summing_makes_a_class_win_that_no_single_coco_class_would():
    # per COCO class: wall 0.4, chair-a 0.3, chair-b 0.3 -> reduced: wall 0.4, chair 0.6.
    # The first threshold sees max COCO prob 0.4, so use thresholds that let it through.
    cls = _logits([[math.log(0.4), math.log(0.3), math.log(0.3), -BIG, -BIG]])
    mask = torch.full((1, 1, 3), BIG)
    sem, _ = reduced_panoptic(cls, mask, TOY, THING, object_mask_threshold=0.35)
    assert sem.tolist() == [[2, 2, 2]]
    # with a threshold between 0.4 and 0.6 the query fails the first (per-COCO-class) test
    sem, _ = reduced_panoptic(cls, mask, TOY, THING, object_mask_threshold=0.5)
    assert sem.tolist() == [[0, 0, 0]]


def test_no_object_and_low_scores_are_dropped():
    cls = _logits([[0.0, 0.0, 0.0, 0.0, BIG],      # no object
                   [1.0, 1.0, 1.0, -BIG, -BIG]])   # best COCO prob 1/3 < 0.8
    sem, inst = reduced_panoptic(cls, torch.full((2, 2, 2), BIG), TOY, THING)
    assert sem.abs().sum() == 0 and inst.abs().sum() == 0


def test_overlap_rule_stuff_merge_and_thing_ids():
    H, W = 2, 6
    cls = _logits([
        [BIG, -BIG, -BIG, -BIG, -BIG],   # q0 wall: columns 0-1
        [BIG, -BIG, -BIG, -BIG, -BIG],   # q1 wall: columns 4-5 except (0, 5) -> merged with q0
        [-BIG, BIG, -BIG, -BIG, -BIG],   # q2 chair: columns 2-3
        [-BIG, -BIG, BIG, -BIG, -BIG],   # q3 chair (the other COCO chair class): pixel (0, 5)
        [-BIG, BIG, -BIG, -BIG, -BIG],   # q4 chair: weak (sigmoid 0.52) over columns 1-4
    ])
    m = torch.full((5, H, W), -BIG)
    m[0, :, 0:2] = BIG
    m[1, :, 4:6] = BIG
    m[1, 0, 5] = -BIG
    m[2, :, 2:4] = BIG
    m[3, 0, 5] = BIG
    m[4, :, 1:5] = 0.1  # its own mask (>= 0.5) is 8 pixels but it owns none: dropped
    sem, inst = reduced_panoptic(cls, m, TOY, THING)
    assert sem.tolist() == [[1, 1, 2, 2, 1, 2],
                            [1, 1, 2, 2, 1, 1]]
    assert inst.tolist() == [[0, 0, 1, 1, 0, 2],
                             [0, 0, 1, 1, 0, 0]]
    # q1 also claims (0, 5) as its own (sigmoid 0.5) but q3 owns it: q1 keeps 3 of its 4
    # pixels, 0.75 < overlap_threshold 0.8 -> q1 is dropped and its pixels are void.
    m[1, 0, 5] = 0.0
    sem, _ = reduced_panoptic(cls, m, TOY, THING)
    assert sem.tolist() == [[1, 1, 2, 2, 0, 2],
                            [1, 1, 2, 2, 0, 0]]
    sem, _ = reduced_panoptic(cls, m, TOY, THING, overlap_threshold=0.75)
    assert sem[:, 4].tolist() == [1, 1]


def test_segment_kept_only_where_its_own_mask_passes_one_half():
    cls = _logits([[BIG, -BIG, -BIG, -BIG, -BIG], [-BIG, BIG, -BIG, -BIG, -BIG]])
    m = torch.tensor([[[3.0, 3.0, 3.0, 3.0, 3.0]], [[-5.0, -5.0, -5.0, -5.0, -1.0]]])
    # q1 owns no pixel (argmax everywhere q0) -> dropped; q0 keeps all 5
    sem, _ = reduced_panoptic(cls, m, TOY, THING)
    assert sem.tolist() == [[1, 1, 1, 1, 1]]
    # q0 now below one half at pixel 4: q0 still owns it by argmax (0.27 vs 0.12) but does not
    # paint it -> void there; 4/4 of its own mask is its area share, so it stays.
    m[0, 0, 4] = -1.0
    m[1, 0, 4] = -2.0
    sem, _ = reduced_panoptic(cls, m, TOY, THING)
    assert sem.tolist() == [[1, 1, 1, 1, 0]]


def _reference(cls, masks, table, thing, thr=0.8, overlap=0.8):
    """The fork's panoptic_inference_scannet_reduced, re-derived with explicit per-query loops."""
    n_coco = cls.shape[1] - 1
    kept_scores, kept_labels, kept_masks = [], [], []
    for q in range(cls.shape[0]):
        p = cls[q].softmax(-1)
        if int(p.argmax()) == n_coco or float(p.max()) <= thr:
            continue
        valid = [c for c in range(n_coco) if int(table[c]) >= 0]
        z = torch.stack([cls[q, c] for c in valid]).softmax(-1)
        summed = [0.0] * len(thing)
        for c, pc in zip(valid, z.tolist()):
            summed[int(table[c])] += pc
        label = max(range(len(thing)), key=lambda k: (summed[k], -k))
        if summed[label] > thr:
            kept_scores.append(summed[label])
            kept_labels.append(label)
            kept_masks.append(masks[q].sigmoid())
    H, W = masks.shape[1:]
    sem = torch.zeros(H, W, dtype=torch.long)
    seg = torch.zeros(H, W, dtype=torch.long)
    if not kept_masks:
        return sem, seg
    prob = torch.stack([s * m for s, m in zip(kept_scores, kept_masks)])
    owner = prob.argmax(0)
    stuff_seg, next_seg = {}, 1
    for k, (label, m) in enumerate(zip(kept_labels, kept_masks)):
        area, orig = int((owner == k).sum()), int((m >= 0.5).sum())
        region = (owner == k) & (m >= 0.5)
        if area == 0 or orig == 0 or not region.any() or area / orig < overlap:
            continue
        if not thing[label]:
            if label in stuff_seg:
                seg[region] = stuff_seg[label]
                sem[region] = label
                continue
            stuff_seg[label] = next_seg
        seg[region] = next_seg
        sem[region] = label
        next_seg += 1
    return sem, seg


def test_matches_an_independent_re_derivation_on_random_logits():
    g = torch.Generator().manual_seed(1)
    for trial in range(30):
        q = 6
        cls = torch.randn(q, 5, generator=g) * 4
        masks = torch.randn(q, 5, 7, generator=g) * 3
        sem, inst = reduced_panoptic(cls, masks, TOY, THING, 0.5, 0.6)
        ref_sem, ref_seg = _reference(cls, masks, TOY, THING, 0.5, 0.6)
        assert torch.equal(sem, ref_sem), trial
        # things: same segments; stuff: instance 0
        thing = torch.tensor(THING)[ref_sem]
        assert torch.equal(inst > 0, thing)
        for seg_id in ref_seg[thing].unique().tolist():
            assert len(inst[ref_seg == seg_id].unique()) == 1


def test_keeping_only_the_kept_queries_changes_nothing():
    # The Mask2Former wrapper upsamples only the queries kept_queries lets through.
    g = torch.Generator().manual_seed(2)
    for _ in range(20):
        cls = torch.randn(8, 5, generator=g) * 4
        masks = torch.randn(8, 4, 6, generator=g) * 3
        keep, scores, labels = kept_queries(cls, TOY, 3, 0.5)
        assert len(scores) == len(labels) == int(keep.sum())
        full = reduced_panoptic(cls, masks, TOY, THING, 0.5, 0.6)
        sub = reduced_panoptic(cls[keep], masks[keep], TOY, THING, 0.5, 0.6)
        assert torch.equal(full[0], sub[0]) and torch.equal(full[1], sub[1])


def test_table_facts_from_panoptic_liftings_files():
    table, names = coco_reduction()
    assert len(names) == 133 and names[0] == "person" and names[132] == "rug-merged"
    scannet = {int(r["id"]): r["name"] for r in read_table("scannet21")}
    by_coco = dict(zip(names, table.tolist()))
    assert scannet[by_coco["person"]] == "person"
    assert scannet[by_coco["chair"]] == "chair"
    assert scannet[by_coco["couch"]] == "sofa"
    assert scannet[by_coco["dining table"]] == "table" and scannet[by_coco["table-merged"]] == "table"
    assert scannet[by_coco["tv"]] == "television"
    assert scannet[by_coco["wall-other-merged"]] == "wall" and scannet[by_coco["wall-brick"]] == "wall"
    assert scannet[by_coco["ceiling-merged"]] == "ceiling"
    assert scannet[by_coco["rug-merged"]] == "floor"
    assert by_coco["car"] == -1 and by_coco["sky-other-merged"] == -1
    assert sum(t < 0 for t in table.tolist()) == 31
    vocab = vocabulary_from_config({"name": "scannet21", "table": "scannet21"})
    assert [c.name for c in vocab.classes if c.thing] == [
        "bed", "chair", "sofa", "refridgerator", "television", "person", "toilet", "sink", "bag"]
    assert len(vocab.classes) == 21 and vocab.classes[-1].name == "otherprop"
