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


def counts(index: np.ndarray, weights: np.ndarray | None, minlength: int = 0) -> np.ndarray:
    """int64 bincount of index [N], each entry counting `weights` [N] pixels (None = 1 each).

    Weighted sums are float64, exact for integer totals below 2^53 (every scan there is)."""
    if weights is None:
        return np.bincount(index, minlength=minlength)
    return np.rint(np.bincount(index, weights=weights, minlength=minlength)).astype(np.int64)


def pair_counts(a: np.ndarray, na: int, b: np.ndarray, nb: int, weights: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sparse joint histogram of two index arrays.

    a [N] in 0..na-1, b [N] in 0..nb-1 -> (ia [M], ib [M], count [M]) for the M pairs that occur
    (pairs sorted by (ia, ib)); weights [N]: pixels each entry stands for (None = 1).
    """
    joint = a * nb + b
    if na * nb < _DENSE_LIMIT:
        hist = counts(joint, weights, na * nb)
        keys = np.flatnonzero(hist)
        hist = hist[keys]
    elif weights is None:
        keys, hist = np.unique(joint, return_counts=True)
    else:
        keys, inverse = np.unique(joint, return_inverse=True)
        hist = counts(inverse.reshape(-1), weights, keys.size)
    return keys // nb, keys % nb, hist.astype(np.int64)


def tabulate(columns: list[np.ndarray], weights: np.ndarray | None = None
             ) -> tuple[list[np.ndarray], np.ndarray]:
    """Distinct rows of aligned int columns (C arrays [N]) and how many pixels each stands for.

    -> (C arrays [M] of the distinct rows, in lexicographic order; int64 counts [M]).  Columns are
    compacted first, so the packed row key stays small whatever the ids' range."""
    if not columns[0].size:
        return [np.zeros(0, np.int64) for _ in columns], np.zeros(0, np.int64)
    values, key, radix = [], np.zeros(columns[0].size, np.int64), 1
    for col in columns:
        uniq, idx = compact(col)
        values.append(uniq)
        radix *= uniq.size
        if radix >= 1 << 62:  # too many distinct ids to pack: sort the rows themselves
            rows, inverse = np.unique(np.stack(columns, 1), axis=0, return_inverse=True)
            return [rows[:, c].astype(np.int64) for c in range(len(columns))], counts(
                inverse.reshape(-1), weights, len(rows))
        key *= uniq.size
        key += idx
    keys, inverse = compact(key)
    total = counts(inverse, weights, keys.size)
    out = []
    for uniq in reversed(values):  # unpack the mixed-radix key, last column first
        out.append(uniq[keys % uniq.size])
        keys = keys // uniq.size
    return out[::-1], total

