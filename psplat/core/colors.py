"""The one colour map module: label ids, panoptic (class, instance) pairs and depth to RGB.

Used by the run's panels (psplat/core/viz.py), the viewer and the synthetic scene's preview, so a
class or an instance has the same colour in every picture psplat writes.
"""

from __future__ import annotations

import numpy as np
from torch import Tensor

VOID = (0, 0, 0)


def label_colors(n: int, seed: int = 7) -> np.ndarray:
    """[n, 3] uint8 distinct-ish colours for ids 0..n-1; id 0 (void / no instance) is black.

    A fixed seed, and colour i does not depend on n, so ids keep their colours across pictures.
    """
    rng = np.random.default_rng(seed)
    cols = rng.integers(40, 256, size=(max(int(n), 1), 3)).astype(np.uint8)
    cols[0] = VOID
    return cols


def _as_numpy(labels) -> np.ndarray:
    return labels.detach().cpu().numpy() if isinstance(labels, Tensor) else np.asarray(labels)


def colorize_labels(labels: Tensor | np.ndarray, n: int | None = None) -> np.ndarray:
    """[H, W] int labels -> [H, W, 3] uint8 (label_colors; n = at least this many ids)."""
    lab = _as_numpy(labels)
    n = int(max(n or 0, lab.max() + 1 if lab.size else 1))
    return label_colors(n)[lab]


def key_colors(keys: np.ndarray, salt: int = 0) -> np.ndarray:
    """[N] int64 keys of any size -> [N, 3] uint8 bright colours, a fixed hash of (key, salt).

    For keys too large for a table (e.g. class * 100000 + instance). Written by hand: a 32-bit
    integer mix (xorshift-multiply, as in common hash finalisers), one per colour channel.
    """
    k = np.asarray(keys, np.int64).ravel()
    out = []
    for c in range(3):
        h = (k * 374761393 + (c + 1) * 668265263 + salt * 144665) & 0xFFFFFFFF
        h = ((h ^ (h >> 13)) * 1103515245) & 0xFFFFFFFF
        h = h ^ (h >> 16)
        out.append(h.astype(np.float64) / 4294967296.0)
    return (60 + 195 * np.stack(out, -1)).astype(np.uint8)


def colorize_panoptic(semantic, instance) -> np.ndarray:
    """[H, W] class + instance ids -> [H, W, 3] uint8: stuff in muted per-class colours, things in
    bright per-(class, instance) colours, void black, segment boundaries darkened."""
    semantic, instance = _as_numpy(semantic).astype(np.int64), _as_numpy(instance).astype(np.int64)
    key = semantic * 100000 + instance
    out = key_colors(key, salt=3).reshape(*key.shape, 3)
    stuff = instance == 0
    out[stuff] = (key_colors(semantic[stuff], salt=5) * 0.55).astype(np.uint8)
    out[semantic == 0] = VOID
    edge = np.zeros(key.shape, bool)
    edge[:, 1:] |= key[:, 1:] != key[:, :-1]
    edge[1:, :] |= key[1:, :] != key[:-1, :]
    out[edge] = out[edge] // 3
    return out


def colorize_depth(depth, max_depth: float = 6.0) -> np.ndarray:
    """[H, W] metres -> [H, W, 3] uint8 RGB (OpenCV's turbo colour map; depth <= 0 black)."""
    import cv2

    d = _as_numpy(depth)
    d8 = np.clip(d / max_depth * 255, 0, 255).astype(np.uint8)
    out = cv2.cvtColor(cv2.applyColorMap(d8, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    out[d <= 0] = VOID
    return out


def depth_to_uint8(depth: Tensor, max_depth: float | None = None) -> np.ndarray:
    """[H, W] depth -> [H, W, 3] uint8 grey, 0 = near, white = max_depth (default: the map's max)."""
    d = depth.detach().cpu().float()
    m = float(max_depth or d.max().clamp_min(1e-6))
    g = (d / m).clamp(0, 1).numpy()
    return np.repeat((g * 255).astype(np.uint8)[..., None], 3, axis=-1)
