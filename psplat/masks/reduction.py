"""Mask2Former (COCO panoptic) -> the 21 ScanNet classes, as Panoptic Lifting does it.

Rule (nihalsid/Mask2Former, mask2former/maskformer_model.py, `panoptic_inference_scannet_reduced`):
  1. per query, softmax over the 133 COCO classes + "no object"; keep queries whose best class
     is not "no object" and whose probability passes object_mask_threshold (0.8);
  2. drop the no-object column, set the logits of COCO classes without a ScanNet counterpart to
     -inf (suppressed: they can never be chosen), softmax again, and SUM the probabilities of
     the COCO classes of each reduced class (a scatter-add);
  3. the reduced class with the largest summed probability is the query's label; keep queries
     whose summed probability passes object_mask_threshold again;
  4. every pixel goes to argmax_q score_q * sigmoid(mask_q); a query's segment is those pixels
     where also sigmoid(mask_q) >= 0.5, and it is dropped when that is under overlap_threshold
     (0.8) of its own mask (sigmoid >= 0.5);
  5. stuff segments of one reduced class merge; things keep one id each (here 1..n per frame).
The table is data: psplat/masks/tables/coco_to_scannet21.csv and scannet21.csv (sources named
there). Their test-time augmentation is not reproduced.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from psplat.masks.detection import paint_segment
from psplat.masks.vocab import read_table


def coco_reduction(table: str = "coco_to_scannet21") -> tuple[Tensor, list[str]]:
    """-> (reduced id per COCO class [C] int64, -1 = suppressed; the COCO class names)."""
    rows = read_table(table)
    ids = [int(r["coco_id"]) for r in rows]
    if ids != list(range(len(ids))):
        raise ValueError(f"tables/{table}.csv: coco_id must be 0..{len(ids) - 1} in order")
    return torch.tensor([int(r["scannet21_id"]) for r in rows]), [r["coco_name"] for r in rows]


def reduce_class_probabilities(coco_logits: Tensor, coco_to_reduced: Tensor, num_reduced: int) -> Tensor:
    """coco_logits [Q, C] (no-object column removed) -> [Q, num_reduced] summed probabilities.

    Column 0 (void) stays 0: suppressed COCO classes get -inf logits, hence probability 0.
    """
    logits = coco_logits.masked_fill((coco_to_reduced < 0)[None], float("-inf"))
    probs = logits.softmax(-1)
    out = probs.new_zeros(probs.shape[0], num_reduced)
    return out.index_add_(1, coco_to_reduced.clamp(min=0), probs)


def kept_queries(class_logits: Tensor, coco_to_reduced: Tensor, num_reduced: int,
                 object_mask_threshold: float) -> tuple[Tensor, Tensor, Tensor]:
    """Steps 1-3: class_logits [Q, C + 1] -> (kept [Q] bool, score [K], reduced label [K]).

    Each query is judged on its own, so a caller may upsample only the kept queries' masks.
    """
    num_coco = class_logits.shape[1] - 1
    pre_scores, pre_labels = F.softmax(class_logits, -1).max(-1)
    keep = pre_labels.ne(num_coco) & (pre_scores > object_mask_threshold)
    reduced = reduce_class_probabilities(class_logits[keep, :-1], coco_to_reduced, num_reduced)
    scores, labels = reduced.max(-1)
    second = scores > object_mask_threshold
    keep[keep.clone()] = second
    return keep, scores[second], labels[second]


def reduced_panoptic(class_logits: Tensor, mask_logits: Tensor, coco_to_reduced: Tensor,
                     thing_flags: list[bool], object_mask_threshold: float = 0.8,
                     overlap_threshold: float = 0.8) -> tuple[Tensor, Tensor]:
    """class_logits [Q, C + 1] (last = no object), mask_logits [Q, H, W] at label resolution
    -> (semantic [H, W] int64 reduced class ids, instance [H, W] int64: things 1..n, stuff 0)."""
    num_coco = class_logits.shape[1] - 1
    if coco_to_reduced.shape[0] != num_coco:
        raise ValueError(f"the model predicts {num_coco} classes but the reduction table has "
                         f"{coco_to_reduced.shape[0]} (a COCO-panoptic checkpoint has 133)")
    h, w = mask_logits.shape[-2:]
    semantic = torch.zeros(h, w, dtype=torch.long)
    instance = torch.zeros(h, w, dtype=torch.long)
    keep, scores, labels = kept_queries(class_logits, coco_to_reduced, len(thing_flags),
                                        object_mask_threshold)
    masks = mask_logits[keep].sigmoid()
    if masks.shape[0] == 0:
        return semantic, instance
    owner = (scores[:, None, None] * masks).argmax(0)
    next_id = 1
    for k in range(masks.shape[0]):
        own = masks[k] >= 0.5
        region = (owner == k) & own
        original = int(own.sum())
        area = int((owner == k).sum())
        if area == 0 or original == 0 or not region.any():
            continue
        if area / original < overlap_threshold:
            continue
        next_id = paint_segment(semantic, instance, region, int(labels[k]), thing_flags, next_id)
    return semantic, instance
