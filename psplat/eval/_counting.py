"""Vectorised counting helpers shared by the metrics.

Everything here is O(N) in the number of pixels where possible: a sort-based `np.unique` over
100 ScanNet frames (~30M pixels) costs seconds, while `np.bincount` over a small dense key range
costs a fraction of that.  The sort is kept only as a fallback for key ranges too large to tabulate.
"""

from __future__ import annotations

import numpy as np

# Largest key range tabulated densely with bincount (int64 counts: 64 MiB at this size).
_DENSE_LIMIT = 1 << 23


def _as_labels(x, name: str) -> np.ndarray:
    """Any integer label map (numpy array, torch tensor, nested list) -> integer numpy array.

    The integer dtype is kept (uint16/int32 maps are converted to int64 only after GT-void pixels are
    dropped, which halves memory traffic at ScanNet size).  torch is not imported: a tensor is
    recognised by its `.detach()`, so metrics work (and import) without it.
    """
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    a = np.asarray(x)
    if np.issubdtype(a.dtype, np.floating):
        # Float tensors holding integer labels are accepted; fractional values mean a caller bug.
        if not np.all(a == np.round(a)):
            raise TypeError(f"{name}: expected integer labels, got non-integral {a.dtype} values")
        a = a.astype(np.int64)
    elif a.dtype == bool:
        a = a.astype(np.int64)
    elif not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"{name}: expected integer labels, got dtype {a.dtype}")
    if a.size and a.min() < 0:
        raise ValueError(f"{name}: labels must be non-negative, found {int(a.min())}")
    return a


def as_int_array(x, name: str) -> np.ndarray:
    """Any integer label map -> int64 numpy array of the same shape (no copy if already int64)."""
    return _as_labels(x, name).astype(np.int64, copy=False)


def labelled_pixels(**arrays) -> list[np.ndarray]:
    """Flatten aligned label maps (one must be `gt_sem`) and drop the GT-void (class 0) pixels.

    Accepts [F, H, W], [H, W] or already flat [N] maps of one shape; returns int64 [M] arrays in
    argument order.  When nothing is void (e.g. the caller already dropped it) and inputs are int64,
    no copy is made, which matters at ~30M pixels.
    """
    a = {k: _as_labels(v, k) for k, v in arrays.items()}
    shapes = {k: v.shape for k, v in a.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"label maps must have identical shapes, got {shapes}")
    a = {k: v.reshape(-1) for k, v in a.items()}
    keep = a["gt_sem"] != 0
    if not keep.all():
        a = {k: v[keep] for k, v in a.items()}
    return [v.astype(np.int64, copy=False) for v in a.values()]


def compact(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relabel non-negative int keys [N] to 0..U-1 in sorted key order.

    Returns (unique_keys [U], index [N]) with unique_keys[index] == keys, like
    np.unique(return_inverse=True) but linear-time when the key range is small.
    """
    if keys.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    kmax = int(keys.max())
    if kmax < _DENSE_LIMIT:
        present = np.bincount(keys, minlength=kmax + 1) > 0
        uniq = np.flatnonzero(present)
        lut = np.cumsum(present, dtype=np.int64) - 1  # key -> rank among present keys
        return uniq.astype(np.int64), lut[keys]
    uniq, inv = np.unique(keys, return_inverse=True)
    return uniq.astype(np.int64), inv.reshape(-1).astype(np.int64)


def pair_counts(a: np.ndarray, na: int, b: np.ndarray, nb: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sparse joint histogram of two index arrays.

    a [N] in 0..na-1, b [N] in 0..nb-1 -> (ia [M], ib [M], count [M]) for the M pairs that occur.
    """
    joint = a * nb + b
    if na * nb < _DENSE_LIMIT:
        counts = np.bincount(joint, minlength=na * nb)
        keys = np.flatnonzero(counts)
        counts = counts[keys]
    else:
        keys, counts = np.unique(joint, return_counts=True)
    return keys // nb, keys % nb, counts.astype(np.int64)

