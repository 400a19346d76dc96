"""Pseudo-mask pixels whose depth does not fit their segment become void (`mask_repair.depth_tol`).

A 2D segmenter's boundaries are a few pixels off, and where a boundary is an occluding edge the
error is not symmetric in 3D: a thing's mask spilling onto the floor *behind* it labels floor
points "chair" in every view that sees them next to the chair, and the 3D model learns the
chair grown over the floor (measured on the generator's boundary jitter: floor -> chair / table
errors doubled at 2x jitter, docs/robustness.md).  The sensor depth tells such pixels apart:

* a pixel of a thing segment farther than the segment's local mean depth by more than
  `rel_tol` (relative) is background the mask spilled onto;
* a pixel of a stuff segment nearer than that segment's local mean depth by more than `rel_tol`
  is an occluding object the stuff mask spilled onto.

Both become void (ignored by every loss), not relabelled: the other views supervise them.
Pixels without depth are left alone.  The local mean is taken over a `window` x `window` box of
the segment's own valid pixels (OpenCV's box filter, a normalised convolution).
"""

from __future__ import annotations

import cv2
import numpy as np

from psplat.data.scene_reader import replace_training_masks


def depth_outliers(semantic: np.ndarray, instance: np.ndarray, depth: np.ndarray, thing_ids,
                   rel_tol: float, window: int = 21) -> np.ndarray:
    """[H, W] bool: pixels whose depth does not fit their pseudo segment (see the module docstring).

    semantic, instance [H, W] one frame's pseudo masks (ids per frame); depth [H, W] metres,
    0 = invalid.
    """
    depth = np.asarray(depth, dtype=np.float32)
    valid = depth > 0
    things = np.isin(semantic, np.asarray(list(thing_ids)))
    key = np.where(things, semantic.astype(np.int64) * (1 << 20) + instance, semantic.astype(np.int64))
    out = np.zeros(semantic.shape, dtype=bool)
    for k in np.unique(key[(semantic > 0) & valid]):
        seg = (key == k) & valid
        m = seg.astype(np.float32)
        total = cv2.boxFilter(m, -1, (window, window), normalize=False, borderType=cv2.BORDER_CONSTANT)
        mean = cv2.boxFilter(depth * m, -1, (window, window), normalize=False,
                             borderType=cv2.BORDER_CONSTANT) / np.maximum(total, 1e-6)
        if k >= (1 << 20):  # a thing: what lies behind it is not it
            out |= seg & (depth > mean * (1.0 + rel_tol))
        else:  # stuff: what stands in front of it is not it
            out |= seg & (depth < mean * (1.0 - rel_tol))
    return out


def void_depth_outliers(scene, rel_tol: float, window: int) -> float:
    """Apply `depth_outliers` to every frame's pseudo masks (scene's stacks replaced by checked
    copies); -> share of the labelled pixels voided."""
    if not 0.0 < rel_tol < 1.0:
        raise ValueError(f"mask_repair.depth_tol must be in (0, 1) or null, got {rel_tol}")
    if window < 3 or window % 2 == 0:
        raise ValueError(f"mask_repair.depth_window must be an odd number >= 3, got {window}")

    sem_all, ins_all = scene.pseudo_semantic.numpy().copy(), scene.pseudo_instance.numpy().copy()
    depths = scene.depths
    thing_ids = scene.classes.thing_ids
    voided = labelled = 0
    for i in range(len(scene.pseudo_semantic)):
        sem, ins = sem_all[i], ins_all[i]
        bad = depth_outliers(sem, ins, depths[i].numpy(), thing_ids, rel_tol, window)
        labelled += int((sem > 0).sum())
        voided += int(bad.sum())
        sem[bad] = 0
        ins[bad] = 0
    replace_training_masks(scene, sem_all, ins_all)
    return voided / max(labelled, 1)
