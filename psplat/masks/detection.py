"""Grounded-SAM post-processing, as pure functions on tensors (tested on hand-made outputs).

The chain for one frame (see `grounded_sam.GroundedSam`):
  1. Grounding DINO scores every (query box, caption token) pair; `prompt_scores` reduces the
     tokens of each class prompt to one score per (box, prompt) (the positive-map form of
     Grounding DINO's phrase rule);
  2. `select_detections`: a box is kept when its best token passes box_threshold, and it names the
     prompt with the highest score, which must pass text_threshold;
  3. `drop_large_boxes`: boxes wider than 70% AND taller than 70% of the image are dropped (the
     rule of the PanopticSplatting group's Grounded-SAM script: such boxes are "the whole room");
  4. `nms_per_class`: greedy non-maximum suppression within each class;
  5. SAM turns each box into a mask; `paint_by_score` gives every pixel to the highest-scoring
     mask covering it, numbers thing segments 1..n per frame and merges stuff into one segment
     per class (instance id 0).
"""

from __future__ import annotations

import torch
from torch import Tensor


def caption_for(prompts: list[str]) -> tuple[str, list[tuple[int, int]]]:
    """Grounding DINO caption "a . b . c ." and each prompt's [start, end) character span."""
    spans, pos, parts = [], 0, []
    for p in prompts:
        spans.append((pos, pos + len(p)))
        parts.append(p)
        pos += len(p) + 3  # " . "
    return " . ".join(parts) + " .", spans


def token_span_map(offsets: Tensor, spans: list[tuple[int, int]]) -> Tensor:
    """offsets [T, 2] tokenizer character offsets -> [P, T] bool: token t lies in prompt p.

    Special tokens have the empty offset (0, 0) and belong to no prompt.
    """
    offsets = torch.as_tensor(offsets)
    start, end = offsets[:, 0], offsets[:, 1]
    real = end > start
    out = torch.zeros(len(spans), offsets.shape[0], dtype=torch.bool)
    for p, (a, b) in enumerate(spans):
        out[p] = real & (start >= a) & (end <= b)
    empty = [p for p in range(len(spans)) if not out[p].any()]
    if empty:
        raise ValueError(f"prompt(s) {empty} map to no token (truncated caption?)")
    return out


def prompt_scores(token_probs: Tensor, span_map: Tensor) -> Tensor:
    """token_probs [Q, T] (sigmoid of Grounding DINO logits), span_map [P, T] -> [Q, P] max per span."""
    masked = token_probs[:, None, :].masked_fill(~span_map[None], float("-inf"))
    return masked.amax(-1)


def select_detections(token_probs: Tensor, span_map: Tensor, prompt_class: Tensor,
                      box_threshold: float, text_threshold: float) -> tuple[Tensor, Tensor, Tensor]:
    """-> (kept query indices [N], class ids [N], scores [N]).

    token_probs [Q, T]; span_map [P, T]; prompt_class [P] class id of each prompt. A box's score is
    its best token over the whole caption (Grounding DINO's box score); it is kept when that passes
    box_threshold and its best prompt passes text_threshold.
    """
    if token_probs.shape[1] != span_map.shape[1]:
        raise ValueError(f"token_probs has {token_probs.shape[1]} tokens, span_map {span_map.shape[1]}")
    any_prompt = span_map.any(0)
    box_score = token_probs.masked_fill(~any_prompt[None], float("-inf")).amax(-1)
    per_prompt = prompt_scores(token_probs, span_map)
    best, which = per_prompt.max(-1)
    keep = (box_score > box_threshold) & (best > text_threshold)
    idx = keep.nonzero().squeeze(1)
    return idx, torch.as_tensor(prompt_class)[which[idx]], box_score[idx]


def drop_large_boxes(boxes: Tensor, width: int, height: int, max_fraction: float = 0.7) -> Tensor:
    """boxes [N, 4] xyxy pixels -> [N] bool keep: False where wider AND taller than the fraction."""
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    return ~((w > max_fraction * width) & (h > max_fraction * height))


def box_iou(a: Tensor, b: Tensor) -> Tensor:
    """a [N, 4], b [M, 4] xyxy -> [N, M] intersection over union."""
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    area_a = (a[:, 2:] - a[:, :2]).clamp(min=0).prod(-1)
    area_b = (b[:, 2:] - b[:, :2]).clamp(min=0).prod(-1)
    return inter / (area_a[:, None] + area_b[None] - inter).clamp(min=1e-12)


def nms_per_class(boxes: Tensor, scores: Tensor, classes: Tensor, iou_threshold: float) -> Tensor:
    """Greedy NMS within each class -> kept indices sorted by descending score.

    Written by hand: torchvision (whose batched_nms does this) is not a dependency. A box is
    suppressed by a higher-scoring kept box of its class with IoU > iou_threshold; ties in score
    keep the lower index.
    """
    order = sorted(range(len(scores)), key=lambda i: (-float(scores[i]), i))
    suppress = (box_iou(boxes, boxes) > iou_threshold) & (classes[:, None] == classes[None, :])
    removed = torch.zeros(len(scores), dtype=torch.bool)
    kept: list[int] = []
    for i in order:
        if not removed[i]:
            kept.append(i)
            removed |= suppress[i]
    return torch.tensor(kept, dtype=torch.long)


def paint_by_score(masks: Tensor, scores: Tensor, classes: Tensor, thing_flags: list[bool]
                   ) -> tuple[Tensor, Tensor]:
    """masks [N, H, W] bool, scores [N], classes [N] -> (semantic, instance) [H, W] int64.

    Each pixel goes to the highest-scoring mask that covers it (ties: the lower index, as the
    reference's strict `score * mask > best` sweep). Thing segments that keep at least one pixel
    get instance ids 1..n in descending score order; stuff pixels get instance 0, so all masks of
    one stuff class form one segment per frame. Uncovered pixels are void (0, 0).
    """
    n, h, w = masks.shape
    semantic = torch.zeros(h, w, dtype=torch.long)
    instance = torch.zeros(h, w, dtype=torch.long)
    if n == 0:
        return semantic, instance
    order = sorted(range(n), key=lambda i: (-float(scores[i]), i))
    owner = torch.full((h, w), -1, dtype=torch.long)
    for i in order:  # highest score first; a pixel keeps its first owner
        owner[masks[i].bool() & (owner < 0)] = i
    next_id = 1
    for i in order:
        region = owner == i
        if region.any():
            next_id = paint_segment(semantic, instance, region, int(classes[i]), thing_flags, next_id)
    return semantic, instance


def paint_segment(semantic: Tensor, instance: Tensor, region: Tensor, c: int,
                  thing_flags: list[bool], next_id: int) -> int:
    """Write class c into semantic[region] (in place); a thing class also gets instance id
    next_id there (stuff stays 0). Returns the next free instance id. Shared by both segmenters'
    post-processing, so their id rule (things 1..n in paint order) is one rule."""
    semantic[region] = c
    if thing_flags[c]:
        instance[region] = next_id
        return next_id + 1
    return next_id
