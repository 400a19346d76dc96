"""One tiny scene in the ScanNet layout (64x48, 12 frames), written by psplat's own writer, for
the reliability tests to break one thing at a time.

Classes: 0 void, 1 wall (stuff), 2 floor (stuff), 3 chair (thing), 4 table (thing).  Every frame
holds a chair box that slides with the frame index and a fixed table box; ground truth equals the
pseudo masks except that its instance ids are scene-level.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from psplat.data.classes import ClassInfo, ClassTable
from psplat.data.scene_writer import write_classes, write_frame, write_intrinsics, write_splits

W, H, N_FRAMES = 64, 48, 12
CLASSES = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "wall", False), ClassInfo(2, "floor", False),
                      ClassInfo(3, "chair", True), ClassInfo(4, "table", True)))
K = np.array([[50.0, 0.0, W / 2], [0.0, 50.0, H / 2], [0.0, 0.0, 1.0]])


def pose(i: int) -> np.ndarray:
    """Camera-to-world of frame i: a slow slide along x with a small yaw (rigid)."""
    a = 0.02 * i
    c2w = np.eye(4)
    c2w[:3, :3] = [[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]]
    c2w[:3, 3] = (0.05 * i, 0.0, 0.0)
    return c2w


def labels(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """-> (semantic, pseudo instance ids per frame, GT instance ids), each [H, W] int64."""
    sem = np.ones((H, W), np.int64)
    sem[36:] = 2
    pseudo, gt = np.zeros((H, W), np.int64), np.zeros((H, W), np.int64)
    x = 8 + i
    sem[14:34, x:x + 14], pseudo[14:34, x:x + 14], gt[14:34, x:x + 14] = 3, 1, 11
    sem[24:40, 40:56], pseudo[24:40, 40:56], gt[24:40, 40:56] = 4, 2, 12
    return sem, pseudo, gt


def frame_arrays(i: int) -> dict:
    v, u = np.mgrid[0:H, 0:W] / np.array([H, W])[:, None, None]
    sem, pseudo, gt = labels(i)
    rgb = np.stack([0.2 + 0.6 * u, 0.3 + 0.5 * v, 0.5 + 0.3 * np.sin(3 * u + i)], -1)
    rgb[sem == 3] = (0.8, 0.2, 0.2)
    rgb[sem == 4] = (0.2, 0.7, 0.3)
    depth = 2.0 - 0.5 * (sem >= 3) + 0.01 * v
    return dict(color=rgb, depth=depth, c2w=pose(i), pseudo_semantic=sem, pseudo_instance=pseudo,
                gt_semantic=sem, gt_instance=gt)


def build_scene(root: str | Path, color_ext: str = ".jpg", splits: bool = False,
                classes: ClassTable = CLASSES) -> Path:
    """Write the scene under root (splits.json only when `splits`; default split otherwise)."""
    root = Path(root)
    write_classes(root, classes)
    write_intrinsics(root, K)
    for i in range(N_FRAMES):
        write_frame(root, str(i), color_ext=color_ext, **frame_arrays(i))
    if splits:
        test = [str(i) for i in range(N_FRAMES) if i % 4 == 1]
        write_splits(root, [str(i) for i in range(N_FRAMES) if str(i) not in test], test)
    return root
