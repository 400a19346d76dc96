"""The one fragment builder of the pure-torch rasterizers (torch_3dgs: 3DGS, torch_2dgs: 2DGS).

A *fragment* is a (pixel, primitive) pair that contributes to the pixel.  Both primitives
build their fragment list the same way, once per Projection and without grad:

1. each primitive's candidate pixel box (primitive-specific: ``PixelBoxes``);
2. a cheap dense test of every box pixel (primitive-specific ``box_test``), boxes bucketed
   by size so each bucket is one [G, s, s] test (sparse_ops.box_batches);
3. the candidates radix-sorted on the integer key ``pixel * M + depth rank``: grouped by
   pixel, each pixel's in depth order (ties by index);
4. the exact per-pixel rule on the survivors (primitive-specific ``exact``, with the
   renderer's own arithmetic, so what was tested is what gets blended);
5. the saturation cut (shared here): a primitive whose next transmittance would be
   <= T_MIN ends its pixel and is itself not added (gsplat's rule).

Only steps 1, 2 and 4 differ between primitives; they are plugged in as functions.  The
compiled numba kernel (numba_ewa.py) computes the same list for 3DGS in one go.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from psplat.rasterizers.sparse_ops import box_batches, decode_keys, depth_ranks, padded_cumsum, row_pointers, sort_int

T_MIN = 1e-4  # a pixel is done once its transmittance would fall to this (gsplat)


@dataclass(frozen=True)
class PixelBoxes:
    """Candidate pixel box of each of M primitives: columns [x0, x0 + bw), rows
    [y0, y0 + bh), int64 [M] each (bw or bh 0: no candidate)."""

    x0: Tensor
    y0: Tensor
    bw: Tensor
    bh: Tensor


# box_test(sel [G], s) -> bool [G, s(y), s(x)]: which pixels of the boxes of primitives sel,
# padded to s x s from (x0, y0), may contribute (a superset of the exact rule).
BoxTest = Callable[[Tensor, int], Tensor]
# exact(gid, px, py [F]) -> (valid bool [F], alpha [F], extras): the per-pixel rule; extras
# are per-fragment tensors the primitive keeps (e.g. the 2DGS kernel branch).
ExactRule = Callable[[Tensor, Tensor, Tensor], tuple[Tensor, Tensor, tuple[Tensor, ...]]]


@dataclass(frozen=True)
class FragmentList:
    """Kept fragments sorted by (pixel, depth rank): pixel, gid [F] long, pixel-centre
    px, py [F], crow [H*W + 1] row pointers, and the primitive's extras [F] each."""

    pixel: Tensor
    gid: Tensor
    px: Tensor
    py: Tensor
    crow: Tensor
    extras: tuple[Tensor, ...] = ()


def candidate_keys(boxes: PixelBoxes, ranks: Tensor, width: int, budget: int,
                   box_test: BoxTest) -> Tensor:
    """-> sort keys (pixel * M + depth rank) [F'] of the candidate fragments, unordered;
    budget bounds the box pixels tested at once."""
    m = max(int(ranks.shape[0]), 1)
    key_base = (boxes.y0 * width + boxes.x0) * m + ranks
    pieces = []
    for s, sel in box_batches(boxes.bw, boxes.bh, budget):
        step = torch.arange(s, device=ranks.device)
        key_offsets = (step[:, None] * width + step[None, :]) * m  # [s(y), s(x)]
        hit = box_test(sel, s)
        pieces.append(torch.masked_select(key_base.index_select(0, sel)[:, None, None]
                                          + key_offsets, hit))
    if not pieces:
        return torch.zeros(0, dtype=torch.long, device=ranks.device)
    return torch.cat(pieces)


def saturation_keep(pixel: Tensor, valid: Tensor, alpha: Tensor, n_pixels: int) -> Tensor:
    """pixel [F] sorted, valid / alpha [F] in each pixel's compositing order -> bool [F]:
    valid and the transmittance after the fragment still > T_MIN.

    log T after each fragment = in-pixel inclusive sum of log1p(-alpha), read as a
    difference of one global float64 prefix sum (float32 would lose the per-pixel precision
    as the sum grows with the pixel count); invalid fragments are transparent.  log T is
    monotone per pixel, so everything behind the stopping fragment goes too.
    """
    alpha = torch.where(valid, alpha, torch.zeros_like(alpha))
    cs = padded_cumsum(torch.log1p(-alpha))
    start = row_pointers(pixel, n_pixels).index_select(0, pixel)
    return valid & ((cs[1:] - cs.index_select(0, start)) > math.log(T_MIN))


def pixel_centres(pixel: Tensor, width: int, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """pixel [F] row-major index -> centre x, y [F] in dtype."""
    row = torch.div(pixel, width, rounding_mode="floor")
    return (pixel - row * width).to(dtype) + 0.5, row.to(dtype) + 0.5


@torch.no_grad()
def build_fragment_list(depths: Tensor, boxes: PixelBoxes, box_test: BoxTest,
                        exact: ExactRule, width: int, height: int, budget: int,
                        dtype: torch.dtype) -> FragmentList:
    """Steps 2-5 of the module docstring for M primitives of depths [M] (compositing order:
    ascending depth, ties by index) -> FragmentList."""
    n_pixels = width * height
    m = max(int(depths.shape[0]), 1)
    ranks, rank_to_id = depth_ranks(depths)
    key = sort_int(candidate_keys(boxes, ranks, width, budget, box_test))[0]
    pixel, gid, px, py = decode_keys(key, m, rank_to_id, width, dtype)
    valid, alpha, extras = exact(gid, px, py)
    keep = saturation_keep(pixel, valid, alpha, n_pixels)
    if not bool(keep.all()):  # one nonzero + gathers beats a masked_select per array
        idx = torch.nonzero(keep).squeeze(1)
        pixel, gid, px, py = (t.index_select(0, idx) for t in (pixel, gid, px, py))
        extras = tuple(t.index_select(0, idx) for t in extras)
    return FragmentList(pixel, gid, px, py, row_pointers(pixel, n_pixels), extras)


def from_row_pointers(crow: Tensor, gid: Tensor, width: int, dtype: torch.dtype,
                      extras: tuple[Tensor, ...] = ()) -> FragmentList:
    """A list given as CSR (crow [H*W + 1], gid [F]; e.g. a compiled kernel's) ->
    FragmentList."""
    n_pixels = int(crow.shape[0]) - 1
    pixel = torch.repeat_interleave(torch.arange(n_pixels, device=crow.device), crow.diff(),
                                    output_size=int(gid.shape[0]))
    px, py = pixel_centres(pixel, width, dtype)
    return FragmentList(pixel, gid, px, py, crow, extras)
