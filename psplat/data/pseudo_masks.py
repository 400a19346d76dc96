"""Turn ground-truth panoptic maps into pseudo masks that fail like an open-vocabulary segmenter.

An off-the-shelf 2D panoptic model run frame by frame (the PanopticSplatting setting) gives
masks that are (a) unassociated across frames: instance ids are arbitrary per frame, (b)
imprecise at boundaries, (c) sometimes of the wrong class, (d) sometimes missing, and (e)
prone to fusing touching objects of one class into one segment.  `make_pseudo_masks`
reproduces each failure with its own rate (all in `PseudoMaskNoise`) so a test can switch any
of them off, and is deterministic per (seed, frame index).

Pipeline for one frame:
  1. segments = one per GT thing instance, one per stuff class present; void stays void.
  2. merge: each pair of 4-adjacent thing segments of one class fuses with prob. merge_rate
     (transitively, so three stacked boxes may become one).
  3. miss: each (merged) segment is dropped to void with prob. thing_miss_rate / stuff_miss_rate.
  4. flip: each surviving segment takes a uniformly drawn other class of its kind (thing ->
     thing, stuff -> stuff) with prob. thing_flip_rate / stuff_flip_rate.
  5. boundary jitter: the whole segment map is warped by a smooth random displacement field
     (RMS length boundary_jitter_px, correlation length jitter_cell_px), which moves every boundary by
     a few pixels without holes or overlaps.
  6. ids: surviving thing segments get ids 1..n in a random order; stuff and void get 0.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from psplat.data.classes import ClassTable


@dataclass(frozen=True)
class PseudoMaskNoise:
    """Noise rates; every default is a moderate open-vocabulary segmenter on indoor frames."""

    boundary_jitter_px: float = 2.0
    """RMS length (pixels) of the smooth displacement that warps segment boundaries; 0 = exact."""
    jitter_cell_px: float = 12.0
    """Correlation length (pixels) of that displacement field (boundaries wobble, not speckle)."""
    thing_flip_rate: float = 0.10
    """Share of thing segments per frame relabelled with another thing class."""
    stuff_flip_rate: float = 0.05
    """Share of stuff segments per frame relabelled with another stuff class (wall <-> ceiling...)."""
    thing_miss_rate: float = 0.05
    """Share of thing segments per frame dropped to void (0)."""
    stuff_miss_rate: float = 0.02
    """Share of stuff segments per frame dropped to void (0)."""
    merge_rate: float = 0.30
    """Share of 4-adjacent same-class thing pairs per frame fused into one segment."""

    def __post_init__(self):
        for name in ("thing_flip_rate", "stuff_flip_rate", "thing_miss_rate", "stuff_miss_rate",
                     "merge_rate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"PseudoMaskNoise.{name} must be in [0, 1], got {value}")
        if self.boundary_jitter_px < 0 or self.jitter_cell_px <= 0:
            raise ValueError("boundary_jitter_px must be >= 0 and jitter_cell_px > 0")

    def scaled(self, factor: float, kind: str = "all") -> "PseudoMaskNoise":
        """The same model with one kind of failure (or all) `factor` times as frequent / as large.

        kind: "all" or one of NOISE_KINDS (boundary = jitter length; flip, miss = thing and
        stuff rates; merge = merge rate). Rates are capped at 1; the jitter correlation length
        is a shape parameter and is never scaled.
        """
        if factor < 0:
            raise ValueError(f"noise scale must be >= 0, got {factor}")
        if kind != "all" and kind not in NOISE_KINDS:
            raise ValueError(f"noise kind must be 'all' or one of {tuple(NOISE_KINDS)}, got '{kind}'")
        changes = {}
        for k, fields in NOISE_KINDS.items():
            if kind in ("all", k):
                for name in fields:
                    value = getattr(self, name) * factor
                    changes[name] = value if name == "boundary_jitter_px" else min(value, 1.0)
        return replace(self, **changes)


# Which fields each kind of failure scales (PseudoMaskNoise.scaled).
NOISE_KINDS = {
    "boundary": ("boundary_jitter_px",),
    "flip": ("thing_flip_rate", "stuff_flip_rate"),
    "miss": ("thing_miss_rate", "stuff_miss_rate"),
    "merge": ("merge_rate",),
}


def _segments(gt_semantic: np.ndarray, gt_instance: np.ndarray, classes: ClassTable):
    """-> (seg [H, W] int64 with 0 = void, seg_class [S+1], seg_thing [S+1] bool)."""
    thing = np.array([c.thing for c in classes.classes])
    is_thing_px = thing[gt_semantic]
    # A thing pixel is keyed by (class, instance); stuff by class alone (one segment per class).
    inst = np.where(is_thing_px, gt_instance, 0)
    key = gt_semantic * (int(inst.max()) + 1) + inst
    key = np.where(gt_semantic == 0, -1, key)  # void sorts first and becomes segment 0
    uniq, seg = np.unique(key, return_inverse=True)
    seg = seg.reshape(gt_semantic.shape).astype(np.int64)
    if uniq.size == 0 or uniq[0] != -1:  # no void pixels: shift so index 0 stays reserved
        seg += 1
        uniq = np.concatenate([[-1], uniq])
    seg_class = np.where(uniq < 0, 0, uniq // (int(inst.max()) + 1))
    seg_thing = thing[seg_class] & (uniq % (int(inst.max()) + 1) > 0) & (uniq >= 0)
    return seg, seg_class.astype(np.int64), seg_thing


def _touching_pairs(seg: np.ndarray, eligible: np.ndarray) -> np.ndarray:
    """-> [P, 2] sorted unique pairs (a < b) of 4-adjacent segments that are both eligible."""
    a = np.concatenate([seg[:, 1:].ravel(), seg[1:, :].ravel()])
    b = np.concatenate([seg[:, :-1].ravel(), seg[:-1, :].ravel()])
    keep = (a != b) & eligible[a] & eligible[b]
    pairs = np.stack([np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])], axis=1)
    return np.unique(pairs, axis=0) if pairs.size else pairs.reshape(0, 2)


def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def _smooth_displacement(shape: tuple[int, int], std_px: float, cell_px: float,
                         rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """-> (dx, dy) [H, W] float32: low-frequency noise with the requested per-pixel std."""
    h, w = shape
    gh, gw = int(np.ceil(h / cell_px)) + 2, int(np.ceil(w / cell_px)) + 2
    fields = []
    for _ in range(2):
        coarse = rng.standard_normal((gh, gw)).astype(np.float32)
        fine = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
        # Interpolation shrinks the variance by a size-dependent amount: renormalise so
        # boundary_jitter_px means the same thing at every resolution.
        fine = (fine - fine.mean()) / max(float(fine.std()), 1e-6)
        fields.append(fine * np.float32(std_px / np.sqrt(2.0)))  # two axes: RMS length = std_px
    return fields[0], fields[1]


def make_pseudo_masks(gt_semantic: np.ndarray, gt_instance: np.ndarray, classes: ClassTable,
                      noise: PseudoMaskNoise, seed: int, frame_index: int) -> tuple[np.ndarray, np.ndarray]:
    """gt_semantic, gt_instance: [H, W] ints -> (pseudo_semantic, pseudo_instance) [H, W] int64.

    Deterministic in (seed, frame_index); ids are never associated across frames.
    """
    gt_semantic = np.asarray(gt_semantic, dtype=np.int64)
    gt_instance = np.asarray(gt_instance, dtype=np.int64)
    if gt_semantic.shape != gt_instance.shape or gt_semantic.ndim != 2:
        raise ValueError(f"expected two [H, W] maps, got {gt_semantic.shape} and {gt_instance.shape}")
    if gt_semantic.size and gt_semantic.max() >= classes.num_classes:
        raise ValueError(f"class id {gt_semantic.max()} beyond the {classes.num_classes}-class table")
    rng = np.random.default_rng([int(seed), int(frame_index)])

    seg, seg_class, seg_thing = _segments(gt_semantic, gt_instance, classes)
    n = seg_class.size

    # 2. merges: union-find over touching same-class thing pairs, decided in sorted pair order.
    parent = np.arange(n)
    pairs = _touching_pairs(seg, seg_thing)
    pairs = pairs[seg_class[pairs[:, 0]] == seg_class[pairs[:, 1]]]
    for (a, b), draw in zip(pairs, rng.random(len(pairs))):
        if draw < noise.merge_rate:
            ra, rb = _find(parent, int(a)), _find(parent, int(b))
            parent[max(ra, rb)] = min(ra, rb)
    group = np.array([_find(parent, i) for i in range(n)])

    # 3./4. misses and flips, decided once per merged group (a fused segment fails as one).
    new_class = seg_class.copy()
    thing_ids, stuff_ids = np.array(classes.thing_ids), np.array(classes.stuff_ids)
    roots = np.unique(group[1:]) if n > 1 else np.zeros(0, dtype=np.int64)
    miss_draw, flip_draw, pick_draw = rng.random(len(roots)), rng.random(len(roots)), rng.random(len(roots))
    for r, miss, flip, pick in zip(roots, miss_draw, flip_draw, pick_draw):
        # Kind by class, not by having an instance: a thing-class region without GT instance
        # (crowd) still confuses with other things.
        thing = classes.is_thing(int(seg_class[r]))
        if miss < (noise.thing_miss_rate if thing else noise.stuff_miss_rate):
            new_class[r] = 0
            continue
        pool = thing_ids if thing else stuff_ids
        others = pool[pool != seg_class[r]]
        if others.size and flip < (noise.thing_flip_rate if thing else noise.stuff_flip_rate):
            new_class[r] = others[int(pick * others.size)]
    labels = group.copy()  # per original segment -> its group's root, root 0 = void
    labels[new_class[group] == 0] = 0

    # 5. boundary jitter on the group map (all segments move together: no holes, no overlaps).
    pseudo = labels[seg]
    if noise.boundary_jitter_px > 0:
        h, w = seg.shape
        dx, dy = _smooth_displacement((h, w), noise.boundary_jitter_px, noise.jitter_cell_px, rng)
        u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        warped = cv2.remap(pseudo.astype(np.float32), u + dx, v + dy, interpolation=cv2.INTER_NEAREST,
                           borderMode=cv2.BORDER_REPLICATE)
        pseudo = np.rint(warped).astype(np.int64)  # indices < 2^24 are exact in float32

    # 6. per-frame instance ids: a random permutation of 1..n over the thing groups still visible.
    semantic = new_class[pseudo]
    present = np.unique(pseudo)
    present = present[(present > 0) & seg_thing[present]]
    ids = np.zeros(n, dtype=np.int64)
    ids[present] = rng.permutation(len(present)) + 1
    instance = ids[pseudo]
    return semantic.astype(np.int64), instance
