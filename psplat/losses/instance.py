"""Instance criterion: dice + BCE between matched query masks and pseudo instance masks."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from psplat.losses.edge_weights import edge_weights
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


def dice_loss(pred: Tensor, target: Tensor, weight: Tensor | None = None) -> Tensor:
    """pred, target [K, P] (weight [P] per pixel, None = 1) -> mean over K of 1 - dice."""
    wp = pred if weight is None else pred * weight  # weighted: 2 Σ w p t / (Σ w p + Σ w t)
    inter = (wp * target).sum(-1)
    wt = target if weight is None else target * weight
    return (1 - (2 * inter + 1) / (wp.sum(-1) + wt.sum(-1) + 1)).mean()


@torch.no_grad()
def co_owner_groups(pred: Tensor, masks: Tensor, tgt_idx: Tensor, q_idx: Tensor, share: float,
                    min_mask_frac: float = 0.1) -> Tensor:
    """Unmatched queries that lie inside one matched pseudo mask: [K, Q] bool membership.

    pred [Q, P] query probabilities, masks [G, P] pseudo masks, (tgt_idx, q_idx) [K] the
    Hungarian pairs.  Row k holds its own query q_idx[k] and every *unmatched* query u with at
    least `share` of its (soft) mass on these thing pixels inside mask tgt_idx[k], covering at
    least `min_mask_frac` of that mask.

    Why: a 2D segmenter often returns two touching objects of one class as one segment (the
    generator's merge noise; real segmenters under-segment the same way).  One-to-one matching
    then pulls the matched query over both objects and pushes the second object's own query off
    it, in every such frame, so the frames that do separate the two are outvoted.  Scoring the
    merged mask against the *sum* of the queries inside it makes those frames neutral about the
    split: they still teach "these pixels are these objects", not "one object".
    """
    k, q = tgt_idx.shape[0], pred.shape[0]
    groups = torch.zeros(k, q, dtype=torch.bool, device=pred.device)
    groups[torch.arange(k, device=pred.device), q_idx] = True
    unmatched = torch.ones(q, dtype=torch.bool, device=pred.device)
    unmatched[q_idx] = False
    if k == 0 or not bool(unmatched.any()):
        return groups
    m = masks[tgt_idx]  # [K, P]
    inside = m @ pred.T  # [K, Q] mass of each query inside each matched mask
    mass = pred.sum(-1).clamp_min(1e-8)  # [Q]
    joins = (inside >= share * mass[None]) & (inside >= min_mask_frac * m.sum(-1, keepdim=True))
    return groups | (joins & unmatched[None])


def instance_losses(instance_probs: Tensor, pseudo_semantic: Tensor, pseudo_instance: Tensor,
                    thing_ids: Tensor, w_dice: float = 1.0, w_bce: float = 1.0,
                    max_dice_cost: float | None = None, co_owner_share: float | None = None,
                    edge_radius_px: int | None = None, edge_min_weight: float = 0.2
                    ) -> dict[str, Tensor]:
    """instance_probs [H, W, Q] rendered query maps -> unweighted {'ins_dice', 'ins_bce'}.

    max_dice_cost: matches above it are rejected (`hungarian_match`); a frame left without any
    match contributes zero (with a graph, so the step's backward still runs).
    co_owner_share (`loss.match.co_owner_share`; None = off): a matched mask is scored against
    the summed probabilities of its query and the unmatched queries lying inside it
    (`co_owner_groups`) instead of its query alone.
    edge_radius_px (`loss.edge_weight`; None = off): dice and BCE weight each thing pixel by its
    distance to the boundary of its pseudo segment (`psplat.losses.edge_weights`); the matching
    cost stays unweighted.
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
    if co_owner_share is None:
        p = pred[q_idx]
    else:
        p = co_owner_groups(pred.detach(), masks, tgt_idx, q_idx, co_owner_share).to(pred.dtype) @ pred
    t = masks[tgt_idx]
    if edge_radius_px is None:
        return {"ins_dice": dice_loss(p, t),
                "ins_bce": F.binary_cross_entropy(p.clamp(1e-6, 1 - 1e-6), t)}

    # segment map: class and instance together, void and stuff as their own labels
    segments = pseudo_semantic.long() * (int(pseudo_instance.max()) + 1) + pseudo_instance.long()
    w = edge_weights(segments, int(edge_radius_px), float(edge_min_weight)).reshape(-1)[pix]
    bce = F.binary_cross_entropy(p.clamp(1e-6, 1 - 1e-6), t, reduction="none")
    return {"ins_dice": dice_loss(p, t, w), "ins_bce": (bce * w).sum() / (w.sum() * bce.shape[0])}
