"""Per-pixel weights that trust a pseudo mask less near its own boundaries (`loss.edge_weight`).

A 2D segmenter's boundaries are a few pixels off, independently in every frame.  For a 3D point
at true distance d from a boundary (on side A), a view labels it wrong when the boundary moved
past it, i.e. when it lies on the wrong side of the *pseudo* boundary, and then it lies close to
that boundary (distance δ - d for a shift δ > d); a view that labels it right sees it at distance
d - δ, which is large whenever the shift went the other way.  So the distance of a pixel to its
mask's nearest boundary tells, before any training, which labels are the likely wrong ones:
weighting each pixel's loss by a ramp in that distance should widen the right label's margin in
every Gaussian's vote without moving where that margin lies.  Pixels far from any boundary keep
weight 1.

Measured on the generator at twice the default noise (docs/robustness.md): it does
not help there (mIoU 0.2-1.9 lower on three rooms, PQ within the seed spread), so it is off by
default; kept for masks whose boundary errors are larger than the generator's.

    w(p) = min_weight + (1 - min_weight) * min(1, dist(p) / radius_px)

dist: chessboard distance (pixels) to the nearest pixel with another label, counting void as a
label (the depth check voids pixels at boundaries, so a void neighbour is a boundary too); a
pixel touching another label has dist 0.  Computed on the device with max-pooling dilations
(one per pixel of radius), so a GPU step never waits for the CPU.  Written here: no library in
our dependencies has a label-boundary distance on torch tensors.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def label_boundary(labels: Tensor) -> Tensor:
    """[H, W] integer labels -> [H, W] bool: the pixel has a 4-neighbour with another label."""
    edge = torch.zeros(labels.shape, dtype=torch.bool, device=labels.device)
    dx = labels[:, 1:] != labels[:, :-1]
    dy = labels[1:] != labels[:-1]
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    edge[1:] |= dy
    edge[:-1] |= dy
    return edge


def boundary_distance(labels: Tensor, max_px: int) -> Tensor:
    """[H, W] labels -> [H, W] float: chessboard distance to the nearest boundary pixel
    (`label_boundary`), capped at max_px."""
    reached = label_boundary(labels).float()[None, None]
    dist = torch.full(labels.shape, float(max_px), device=labels.device)
    dist[reached[0, 0] > 0] = 0.0
    for k in range(1, max_px):
        reached = F.max_pool2d(reached, 3, stride=1, padding=1)
        newly = (reached[0, 0] > 0) & (dist == float(max_px))
        dist[newly] = float(k)
    return dist


def edge_weights(labels: Tensor, radius_px: int, min_weight: float) -> Tensor:
    """[H, W] labels -> [H, W] float weights in [min_weight, 1] (module docstring)."""
    if radius_px <= 0:
        raise ValueError(f"loss.edge_weight.radius_px must be a positive integer, got {radius_px}")
    if not 0.0 <= min_weight <= 1.0:
        raise ValueError(f"loss.edge_weight.min_weight must be in [0, 1], got {min_weight}")
    dist = boundary_distance(labels, radius_px)
    return min_weight + (1.0 - min_weight) * (dist / radius_px).clamp(max=1.0)
