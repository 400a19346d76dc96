"""Per-frame Hungarian assignment of pseudo instance masks to rendered query masks.

Matching is discrete and runs under no_grad; it returns indices only (Mask2Former's split of
matcher and criterion).  The assignment itself is scipy's `linear_sum_assignment`.
"""

from __future__ import annotations

import warnings

import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor


def dice_cost(pred: Tensor, target: Tensor) -> Tensor:
    """pred [Q, P] in [0,1], target [G, P] binary -> [G, Q] 1 - dice."""
    inter = target @ pred.T
    return 1.0 - (2 * inter + 1.0) / (target.sum(-1, keepdim=True) + pred.sum(-1)[None] + 1.0)


def bce_cost(pred: Tensor, target: Tensor, eps: float = 1e-6) -> Tensor:
    """pred [Q, P] in [0,1], target [G, P] binary -> [G, Q] mean binary cross-entropy."""
    p = pred.clamp(eps, 1 - eps)
    pos, neg = -torch.log(p), -torch.log(1 - p)  # [Q, P]
    return (target @ pos.T + (1 - target) @ neg.T) / pred.shape[-1]


@torch.no_grad()
def hungarian_match(pred: Tensor, target: Tensor, w_dice: float = 1.0, w_bce: float = 1.0,
                    max_dice_cost: float | None = None) -> tuple[Tensor, Tensor]:
    """Assign each target mask a distinct query.

    pred [Q, P] rendered query probabilities, target [G, P] binary pseudo masks (same pixels).
    Returns (target_idx [K], query_idx [K]) with K = min(G, Q).  With more masks than queries
    only Q of them can be matched: those are chosen by the assignment, and a warning says so.

    max_dice_cost (`loss.match.max_dice_cost`; None = keep every pair): pairs whose dice cost
    (1 - dice) exceeds it are dropped after the assignment, so a query is not pulled onto a mask
    it barely overlaps (the PanopticSplatting authors' code rejects matches above 0.9).
    """
    if target.shape[0] == 0:
        empty = torch.zeros(0, dtype=torch.long, device=pred.device)
        return empty, empty
    if target.shape[0] > pred.shape[0]:
        warnings.warn(f"{target.shape[0]} pseudo instances but only {pred.shape[0]} queries: "
                      f"matching {pred.shape[0]}; raise head.num_queries", stacklevel=2)
    dice = dice_cost(pred.float(), target.float())
    cost = w_dice * dice + w_bce * bce_cost(pred.float(), target.float())
    rows, cols = linear_sum_assignment(cost.cpu().numpy())
    rows = torch.as_tensor(rows, dtype=torch.long, device=pred.device)
    cols = torch.as_tensor(cols, dtype=torch.long, device=pred.device)
    if max_dice_cost is not None:
        keep = dice[rows, cols] <= max_dice_cost
        rows, cols = rows[keep], cols[keep]
    return rows, cols
