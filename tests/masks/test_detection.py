"""Grounded-SAM post-processing on hand-made detector outputs, pixel by pixel."""

import itertools

import pytest
import torch

from psplat.masks.detection import (
    box_iou,
    caption_for,
    drop_large_boxes,
    nms_per_class,
    paint_by_score,
    select_detections,
    token_span_map,
)
from psplat.masks.grounded_sam import chunk_prompts

# void, wall (stuff), chair (thing), table (thing)
THING = [False, False, True, True]


def test_caption_and_token_spans():
    caption, spans = caption_for(["wall", "office chair"])
    assert caption == "wall . office chair ."
    assert [caption[a:b] for a, b in spans] == ["wall", "office chair"]
    # BERT-like offsets: [CLS] wall . office chair . [SEP]
    offsets = torch.tensor([[0, 0], [0, 4], [5, 6], [7, 13], [14, 19], [20, 21], [0, 0]])
    m = token_span_map(offsets, spans)
    assert m.tolist() == [[False, True, False, False, False, False, False],
                          [False, False, False, True, True, False, False]]


def test_prompt_without_tokens_is_an_error():
    with pytest.raises(ValueError, match="no token"):
        token_span_map(torch.tensor([[0, 0], [0, 4], [0, 0]]), [(0, 4), (7, 12)])


def test_select_detections_thresholds_and_best_prompt():
    # tokens: [CLS] wall . chair . [SEP]  -> prompt 0 = token 1, prompt 1 = token 3
    span = torch.tensor([[0, 1, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0]], dtype=torch.bool)
    probs = torch.tensor([
        [0.9, 0.30, 0.99, 0.20, 0.1, 0.9],   # 0: best prompt wall 0.30 (special/'.' tokens ignored)
        [0.0, 0.10, 0.00, 0.60, 0.0, 0.0],   # 1: chair 0.60
        [0.0, 0.24, 0.00, 0.20, 0.0, 0.0],   # 2: box score 0.24 <= 0.25: dropped
        [0.0, 0.25, 0.00, 0.10, 0.0, 0.0],   # 3: exactly the threshold: dropped (strict >)
        [0.0, 0.40, 0.00, 0.41, 0.0, 0.0],   # 4: chair 0.41 beats wall 0.40
    ])
    idx, cls, score = select_detections(probs, span, torch.tensor([1, 2]), 0.25, 0.25)
    assert idx.tolist() == [0, 1, 4]
    assert cls.tolist() == [1, 2, 2]
    assert score.tolist() == pytest.approx([0.30, 0.60, 0.41])
    # the text threshold applies to the chosen prompt's score
    idx, _, _ = select_detections(probs, span, torch.tensor([1, 2]), 0.25, 0.35)
    assert idx.tolist() == [1, 4]


def test_large_box_rule_needs_both_dimensions():
    W, H = 100, 50
    boxes = torch.tensor([[0, 0, 71, 36], [0, 0, 71, 30], [0, 0, 60, 50], [0, 0, 70, 35],
                          [10, 5, 100, 50]], dtype=torch.float)
    # wide and tall -> dropped; only wide / only tall / exactly 70% -> kept
    assert drop_large_boxes(boxes, W, H).tolist() == [False, True, True, True, False]


def _brute_force_nms(boxes, scores, classes, thr):
    """Every kept set that a greedy pass must produce: check by definition, all pairs."""
    order = sorted(range(len(scores)), key=lambda i: -float(scores[i]))
    kept = []
    for i in order:
        ok = True
        for j in kept:
            if classes[i] == classes[j]:
                a, b = boxes[i].tolist(), boxes[j].tolist()
                iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
                ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
                inter = iw * ih
                union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
                if inter / union > thr:
                    ok = False
        if ok:
            kept.append(i)
    return kept


def test_nms_per_class_hand_case():
    boxes = torch.tensor([[0, 0, 10, 10], [1, 0, 11, 10], [0, 0, 10, 10], [20, 20, 30, 30]],
                         dtype=torch.float)
    scores = torch.tensor([0.5, 0.9, 0.8, 0.1])
    classes = torch.tensor([2, 2, 3, 2])
    # box 0 overlaps box 1 (IoU 9/11) of its class with a higher score: suppressed; box 2 is
    # another class, box 3 overlaps nothing.
    assert nms_per_class(boxes, scores, classes, 0.5).tolist() == [1, 2, 3]
    assert nms_per_class(boxes, scores, classes, 0.9).tolist() == [1, 2, 0, 3]


def test_nms_matches_brute_force_on_random_boxes():
    g = torch.Generator().manual_seed(3)
    for _ in range(20):
        n = 12
        xy = torch.rand(n, 2, generator=g) * 20
        wh = 2 + torch.rand(n, 2, generator=g) * 10
        boxes = torch.cat([xy, xy + wh], 1)
        scores = torch.rand(n, generator=g)
        classes = torch.randint(1, 3, (n,), generator=g)
        assert nms_per_class(boxes, scores, classes, 0.3).tolist() == \
            _brute_force_nms(boxes, scores, classes, 0.3)


def test_box_iou_hand_values():
    a = torch.tensor([[0.0, 0, 2, 2]])
    b = torch.tensor([[1.0, 1, 3, 3], [2.0, 2, 4, 4], [0.0, 0, 2, 2]])
    assert box_iou(a, b)[0].tolist() == pytest.approx([1 / 7, 0.0, 1.0])


def test_paint_by_score_pixel_by_pixel():
    H, W = 3, 6
    m = torch.zeros(5, H, W, dtype=torch.bool)
    m[0, :, 0:3] = True          # wall, 0.5
    m[1, :, 3:6] = True          # wall, 0.4  -> the same stuff segment as mask 0
    m[2, 0:2, 1:5] = True        # chair, 0.9 (on top of both walls)
    m[3, 1:3, 4:6] = True        # table, 0.7 (under the chair where they overlap)
    m[4, 0:2, 2:4] = True        # chair, 0.3: entirely under mask 2 -> no pixel, no id
    scores = torch.tensor([0.5, 0.4, 0.9, 0.7, 0.3])
    classes = torch.tensor([1, 1, 2, 3, 2])
    sem, inst = paint_by_score(m, scores, classes, THING)
    assert sem.tolist() == [[1, 2, 2, 2, 2, 1],
                            [1, 2, 2, 2, 2, 3],
                            [1, 1, 1, 1, 3, 3]]
    # things numbered by descending score: chair (0.9) = 1, table (0.7) = 2; stuff has id 0
    assert inst.tolist() == [[0, 1, 1, 1, 1, 0],
                             [0, 1, 1, 1, 1, 2],
                             [0, 0, 0, 0, 2, 2]]
    assert sem.dtype == inst.dtype == torch.int64


def test_paint_empty_frame_is_void():
    sem, inst = paint_by_score(torch.zeros(0, 2, 3, dtype=torch.bool), torch.zeros(0),
                               torch.zeros(0, dtype=torch.long), THING)
    assert sem.tolist() == inst.tolist() == [[0, 0, 0], [0, 0, 0]]


def _reference_sweep(masks, scores, classes):
    """The published script's loop: a mask takes the pixels where score * mask > best so far."""
    H, W = masks.shape[1:]
    best = torch.zeros(H, W)
    sem = torch.zeros(H, W, dtype=torch.long)
    seg = torch.full((H, W), -1)
    for i in range(len(scores)):
        c = float(scores[i]) * masks[i].float() > best
        sem[c] = int(classes[i])
        seg[c] = i
        best[c] = float(scores[i])
    return sem, seg


def test_paint_matches_the_reference_sweep_on_random_masks():
    g = torch.Generator().manual_seed(0)
    for _ in range(10):
        n = 7
        masks = torch.rand(n, 8, 9, generator=g) > 0.6
        scores = torch.randperm(n, generator=g).float() / n + 0.05  # distinct, positive
        classes = torch.randint(1, 4, (n,), generator=g)
        sem, inst = paint_by_score(masks, scores, classes, THING)
        ref_sem, ref_seg = _reference_sweep(masks, scores, classes)
        assert torch.equal(sem, ref_sem)
        # the same partition into thing segments, ids 1..n consecutive per frame
        thing = torch.tensor(THING)[ref_sem]
        assert torch.equal(inst > 0, thing)
        for a, b in itertools.product(range(8), range(9)):
            for c, d in ((a, b + 1), (a + 1, b)):
                if c < 8 and d < 9 and thing[a, b] and thing[c, d]:
                    assert (inst[a, b] == inst[c, d]) == (ref_seg[a, b] == ref_seg[c, d])
        ids = inst.unique()
        assert ids[ids > 0].tolist() == list(range(1, int(inst.max()) + 1))


def test_chunk_prompts_respects_the_token_budget():
    # budget 10: [CLS] [SEP] + (tokens + '.') per prompt
    assert chunk_prompts([1, 2, 3, 1], 10) == [[0, 1], [2, 3]]
    assert chunk_prompts([1] * 4, 10) == [[0, 1, 2, 3]]
    with pytest.raises(ValueError, match="prompt 1"):
        chunk_prompts([1, 9], 10)


def test_sam_box_coordinates_match_the_processors_own(grounded_sam_dir):
    import numpy as np
    from transformers import SamProcessor

    from psplat.masks.grounded_sam import to_sam_boxes

    processor = SamProcessor.from_pretrained(grounded_sam_dir / "sam")
    boxes = [[3.0, 4.0, 40.0, 30.0], [0.0, 0.0, 47.0, 35.0]]
    for h, w in ((36, 48), (50, 20)):
        out = processor(images=[np.zeros((h, w, 3), np.uint8)], input_boxes=[boxes], return_tensors="pt")
        mine = to_sam_boxes(torch.tensor(boxes), out["original_sizes"][0], out["reshaped_input_sizes"][0])
        torch.testing.assert_close(mine, out["input_boxes"][0].float())
