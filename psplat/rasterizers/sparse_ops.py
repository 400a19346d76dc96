"""Sparse per-pixel fragment lists, shared by the pure-torch rasterizers (torch_3dgs, torch_2dgs).

Both rasterizers enumerate the contributing (pixel, primitive) *fragments* once per
Projection, sort them on an integer key ``pixel * M + depth rank``, group them by pixel (CSR
row pointers), split them into pixel chunks and blend each chunk with a sparse matrix
W[pixels, M].  This module holds the kernel-independent parts of that: integer sorting,
key decoding, box bucketing and chunking, segmented prefix sums and the CSR blend pattern.
Nothing here needs grad except the prefix sums, which autograd can differentiate.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cached_property

import torch
import torch.nn.functional as F
from torch import Tensor

# --------------------------------------------------------------------------------- sorting


def sort_int(keys: Tensor) -> tuple[Tensor, Tensor]:
    """Integer keys [K] -> (sorted keys as int64 [K], permutation [K]), stable.

    torch sorts integers by radix on CPU (~15x faster than float keys at 400k elements; int32
    ~1.6x faster than int64), so every sort is phrased on the narrowest integer keys.
    """
    if keys.numel() and keys.dtype == torch.int64 and int(keys.max()) < 2 ** 31 \
            and int(keys.min()) >= -2 ** 31:
        keys = keys.int()
    values, perm = torch.sort(keys, stable=True)
    return values.long(), perm


def argsort_int(keys: Tensor) -> Tensor:
    """Integer keys [K] -> stable argsort [K] (see sort_int)."""
    return sort_int(keys)[1]


def positive_float_order(x: Tensor) -> Tensor:
    """x [K] > 0 -> stable argsort [K].

    Positive IEEE floats order like their bit patterns read as integers, which lets the fast
    integer sort do float sorts (other dtypes fall back to a float sort).
    """
    if x.dtype == torch.float32:
        return argsort_int(x.contiguous().view(torch.int32))
    if x.dtype == torch.float64:
        return argsort_int(x.contiguous().view(torch.int64))
    return torch.argsort(x, stable=True)


def depth_ranks(depths: Tensor) -> tuple[Tensor, Tensor]:
    """depths [M] > 0 -> (rank of each in ascending depth, ties by index; the inverse
    permutation rank -> index), long [M] each."""
    order = positive_float_order(depths)
    ranks = torch.empty_like(order)
    ranks[order] = torch.arange(order.numel(), device=order.device)
    return ranks, order


def decode_keys(key: Tensor, m: int, rank_to_id: Tensor, width: int,
                dtype: torch.dtype) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """key [F] = pixel * m + depth rank -> pixel (long), primitive id (long), pixel-centre
    x, y (dtype), each [F]."""
    pixel = torch.div(key, m, rounding_mode="floor")
    gid = rank_to_id.index_select(0, key - pixel * m)
    row = torch.div(pixel, width, rounding_mode="floor")
    return pixel, gid, (pixel - row * width).to(dtype) + 0.5, row.to(dtype) + 0.5


# -------------------------------------------------------------------------------- chunking

def chunk_ranges(counts: Tensor, budget: int) -> list[tuple[int, int]]:
    """counts [K] -> contiguous [start, end) ranges with sum(counts) <= budget each (an item
    larger than the budget gets a range of its own)."""
    total = torch.cumsum(counts, 0)
    ranges, start, done, n = [], 0, 0, int(counts.shape[0])
    while start < n:
        end = max(int(torch.searchsorted(total, done + budget, right=True)), start + 1)
        ranges.append((start, end))
        done = int(total[end - 1])
        start = end
    return ranges


def bucket_sides(top: int) -> list[int]:
    """-> ascending box sides, the last >= top: 1..8 exactly, then ~25% steps.

    Few buckets (Python overhead per bucket) while padding wastes little of the cheap dense
    per-box test.
    """
    sizes = list(range(1, 9))
    while sizes[-1] < top:
        sizes.append(int(math.ceil(sizes[-1] * 1.25)))
    return sizes


def box_batches(bw: Tensor, bh: Tensor, budget: int) -> Iterator[tuple[int, Tensor]]:
    """Box widths / heights [M] (int64) -> (s, sel [G]) batches of the non-empty boxes.

    Boxes are bucketed by their padded square side s (bucket_sides), so each batch is one
    dense [G, s, s] test; G * s * s <= budget (at least one box per batch).  Every non-empty
    box is in exactly one batch; empty ones (a zero side) in none.
    """
    side = torch.maximum(bw, bh)
    if side.numel() == 0:
        return
    sizes = torch.tensor(bucket_sides(max(int(side.max()), 1)), device=side.device)
    bucket = torch.where((bw > 0) & (bh > 0), torch.searchsorted(sizes, side), -1)
    order = argsort_int(bucket)
    counts = torch.bincount(bucket[bucket >= 0], minlength=int(sizes.numel()))
    pos = int((bucket < 0).sum())  # empty boxes sort first (bucket -1): skip them
    for b in torch.nonzero(counts).squeeze(1).tolist():
        n, s = int(counts[b]), int(sizes[b])
        per_batch = max(1, budget // (s * s))
        for lo in range(pos, pos + n, per_batch):
            yield s, order[lo:min(lo + per_batch, pos + n)]
        pos += n


def row_pointers(row: Tensor, n_rows: int) -> Tensor:
    """row [F] row of each nonzero (any order) -> CSR row pointers [n_rows + 1] of the
    nonzeros sorted by row."""
    return F.pad(torch.cumsum(torch.bincount(row, minlength=n_rows), 0), (1, 0))


@dataclass(frozen=True)
class Fragments:
    """Depth-sorted contributing (pixel, primitive) pairs, grouped by pixel, in pixel chunks.

    crow [H*W + 1] / gid [F] are the whole list (CSR row pointers over pixels, row-major, and
    each fragment's visible-primitive index); chunks split it for the tensor-op blend, each
    backend's chunk type carrying at least its own `gid` slice.  make_chunks builds them on
    first access: the compiled blend reads crow / gid only.
    """

    crow: Tensor
    gid: Tensor
    make_chunks: Callable[[], tuple] = field(repr=False, compare=False)
    # [F] each fragment's opacity where the builder computed it (the compiled 3DGS kernel):
    # the compiled blend then needs no exp of its own
    alpha: Tensor | None = field(default=None, repr=False, compare=False)

    @cached_property
    def chunks(self) -> tuple:
        return self.make_chunks()

    @property
    def count(self) -> int:
        return int(self.gid.shape[0])


@dataclass(frozen=True)
class PixelChunk:
    """The fragments [f0, f1) of the pixel range [p0, p1), fragments grouped by pixel."""

    p0: int
    p1: int
    f0: int
    f1: int
    crow: Tensor  # [p1 - p0 + 1] chunk-local row pointers (into the chunk's fragments)
    row: Tensor  # [f1 - f0] chunk-local pixel of each fragment

    @property
    def start(self) -> Tensor:
        """[F] chunk-local index of the first fragment of the same pixel."""
        return self.crow.index_select(0, self.row)

    @property
    def end(self) -> Tensor:
        """[F] chunk-local index one past the last fragment of the same pixel."""
        return self.crow.index_select(0, self.row + 1)


def pixel_chunks(crow: Tensor, pixel: Tensor, budget: int) -> Iterator[PixelChunk]:
    """crow [P + 1] row pointers of pixel [F] (sorted) -> consecutive pixel chunks of at most
    budget fragments each (a pixel with more gets a chunk of its own)."""
    for p0, p1 in chunk_ranges(crow.diff(), budget):
        f0, f1 = int(crow[p0]), int(crow[p1])
        yield PixelChunk(p0, p1, f0, f1, crow[p0:p1 + 1] - f0, pixel[f0:f1] - p0)


# ------------------------------------------------------------------------ segmented scans

def padded_cumsum(x: Tensor) -> Tensor:
    """x [F] -> float64 [F + 1] prefix sums (0, x0, x0 + x1, ...).

    float64: segments are read as differences of one global sum, which grows with the
    fragment (pixel) count, so float32 would lose the per-segment precision.
    """
    if x.requires_grad:  # autograd path: out= is not differentiable
        return F.pad(torch.cumsum(x, 0, dtype=torch.float64), (1, 0))
    out = torch.empty(x.shape[0] + 1, dtype=torch.float64, device=x.device)  # saves pad's copy
    out[0] = 0
    torch.cumsum(x, 0, dtype=torch.float64, out=out[1:])
    return out


def exclusive(cs: Tensor, start: Tensor) -> Tensor:
    """cs [F + 1] padded prefix sums, start [F] segment starts -> per-fragment exclusive
    in-segment prefix sums [F] (sum of the fragments before it in its segment)."""
    return cs[:-1] - cs.index_select(0, start)


def exclusive_suffix(cs: Tensor, end: Tensor) -> Tensor:
    """cs [F + 1] padded prefix sums, end [F] segment ends -> per-fragment exclusive
    in-segment suffix sums [F] (sum of the fragments behind it in its segment)."""
    return cs.index_select(0, end) - cs[1:]


def segment_sums(cs: Tensor, crow: Tensor) -> Tensor:
    """cs [F + 1] padded prefix sums, crow [R + 1] -> per-row sums [R]."""
    return cs.index_select(0, crow[1:]) - cs.index_select(0, crow[:-1])


# ---------------------------------------------------------------------- CSR blend pattern

def csr(crow: Tensor, col: Tensor, values: Tensor, size: tuple[int, int]) -> Tensor:
    """Sparse CSR [size] from crow [rows + 1], col / values [nnz]; no invariant checks (the
    patterns here are valid by construction and the check costs a pass over them)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "sparse CSR is beta" / invariant-check notices
        return torch.sparse_csr_tensor(crow, col, values, size, check_invariants=False)


@dataclass(frozen=True)
class BlendPattern:
    """Sparsity of one pixel chunk's blend matrix W [rows, cols] (rows: pixels, cols:
    primitives) and of its transpose, built once per Projection so every render and backward
    only supplies values.  The transpose (a sort of the fragments) is built on first use:
    a no-grad render never needs it."""

    rows: int
    cols: int
    crow: Tensor  # [rows + 1]
    col: Tensor  # [F] primitive (column) of each fragment, fragments in row-major order
    row: Tensor  # [F] pixel (row) of each fragment, row-major order

    @cached_property
    def t_perm(self) -> Tensor:
        """[F] row-major -> column-major fragment permutation (rows ascend per column)."""
        return argsort_int(self.col * max(self.rows, 1) + self.row)

    @cached_property
    def t_crow(self) -> Tensor:
        """[cols + 1] row pointers of W^T."""
        return row_pointers(self.col, self.cols)

    @cached_property
    def t_col(self) -> Tensor:
        """[F] pixel (row of W) of each fragment in column-major order."""
        return self.row.index_select(0, self.t_perm)

    def matrix(self, values: Tensor) -> Tensor:
        """values [F] (row-major) -> W [rows, cols]."""
        return csr(self.crow, self.col, values, (self.rows, self.cols))

    def transposed(self, values: Tensor) -> Tensor:
        """values [F] (row-major) -> W^T [cols, rows]."""
        return csr(self.t_crow, self.t_col, values.index_select(0, self.t_perm),
                   (self.cols, self.rows))

    def scatter_matrix(self, dtype: torch.dtype) -> Tensor:
        """[cols, F] 0/1 matrix summing per-fragment rows into their primitive: MKL's CSR
        matmul does this ~7x faster than index_add_ on 2 cores."""
        ones = torch.ones(self.t_perm.shape[0], dtype=dtype, device=self.t_perm.device)
        return csr(self.t_crow, self.t_perm, ones, (self.cols, self.t_perm.shape[0]))


def blend_pattern(crow: Tensor, row: Tensor, col: Tensor, cols: int) -> BlendPattern:
    """crow [rows + 1], row / col [F] of fragments in row-major order -> both CSR layouts."""
    return BlendPattern(int(crow.shape[0]) - 1, cols, crow, col, row)
