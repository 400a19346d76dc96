"""Instance criterion: dice + BCE between matched query masks and pseudo instance masks."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from psplat.losses.matching import hungarian_match


def pseudo_instance_masks(pseudo_semantic: Tensor, pseudo_instance: Tensor, thing_ids: Tensor
                          ) -> tuple[Tensor, Tensor]:
    """Per-frame binary masks of the thing segments.

    pseudo_semantic, pseudo_instance [H, W]; thing_ids [T] class ids that carry instances.
    Returns (masks [G, P] float over the thing pixels, thing_pixels [H*W] bool): the loss is
    computed on pixels of thing classes only (stuff and void carry no instance).
    """
    sem = pseudo_semantic.reshape(-1)
    ins = pseudo_instance.reshape(-1)
    thing_pixels = torch.isin(sem, thing_ids) & (ins > 0)
    ids = ins[thing_pixels]
    uniq = torch.unique(ids)
    masks = (ids[None] == uniq[:, None]).float()
    return masks, thing_pixels


def dice_loss(pred: Tensor, target: Tensor) -> Tensor:
    """pred, target [K, P] -> mean over K of 1 - dice."""
    inter = (pred * target).sum(-1)
    return (1 - (2 * inter + 1) / (pred.sum(-1) + target.sum(-1) + 1)).mean()


def instance_losses(instance_probs: Tensor, pseudo_semantic: Tensor, pseudo_instance: Tensor,
                    thing_ids: Tensor, w_dice: float = 1.0, w_bce: float = 1.0,
                    max_dice_cost: float | None = None) -> dict[str, Tensor]:
    """instance_probs [H, W, Q] rendered query maps -> unweighted {'ins_dice', 'ins_bce'}.

    max_dice_cost: matches above it are rejected (`hungarian_match`); a frame left without any
    match contributes zero (with a graph, so the step's backward still runs).
    """
    q = instance_probs.shape[-1]
    masks, pix = pseudo_instance_masks(pseudo_semantic, pseudo_instance, thing_ids)
    zero = instance_probs.sum() * 0.0
    if masks.shape[0] == 0:
        return {"ins_dice": zero, "ins_bce": zero}
    pred = instance_probs.reshape(-1, q)[pix].T  # [Q, P]
    tgt_idx, q_idx = hungarian_match(pred.detach(), masks, w_dice, w_bce, max_dice_cost)
    if tgt_idx.numel() == 0:
        return {"ins_dice": zero, "ins_bce": zero}
    p, t = pred[q_idx], masks[tgt_idx]
    return {"ins_dice": dice_loss(p, t),
            "ins_bce": F.binary_cross_entropy(p.clamp(1e-6, 1 - 1e-6), t)}
