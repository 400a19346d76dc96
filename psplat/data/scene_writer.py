"""Write a scene in the ScanNet export layout that `scene_reader.load_scene` reads.

Used by the synthetic generator and by test fixtures, so both exercise exactly the files a
real ScanNet export has:

    <scene>/color/<frame>.png|.jpg   <scene>/depth/<frame>.png (uint16 mm)
    <scene>/pose/<frame>.txt         <scene>/intrinsic/intrinsic_{color,depth}.txt (4x4)
    <scene>/{pseudo,gt}_{semantic,instance}/<frame>.png (uint16)
    <scene>/classes.json             <scene>/splits.json

Every function writes one modality so a fixture can leave any file out (or corrupt it) on
purpose.  Arrays are numpy; torch tensors are accepted wherever `np.asarray` works on them.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from psplat.data.classes import ClassTable

# ScanNet stores depth as uint16 millimetres; the reader divides by the same constant.
DEPTH_SCALE = 1000.0


def _ensure_parent(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _imwrite(path: Path, image: np.ndarray, params: list[int] | None = None) -> None:
    # cv2.imwrite reports failure by return value, not exception: surface it.
    if not cv2.imwrite(str(_ensure_parent(path)), image, params or []):
        raise OSError(f"could not write image {path}")


def write_color(root: str | Path, frame: str, rgb: np.ndarray, ext: str = ".png",
                jpeg_quality: int = 95) -> Path:
    """rgb: [H, W, 3] uint8, or float in [0, 1].  ext '.png' (lossless) or '.jpg' (as ScanNet)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"colour frame {frame}: expected [H, W, 3], got {rgb.shape}")
    if rgb.dtype != np.uint8:
        rgb = np.clip(np.round(rgb.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    ext = ext if ext.startswith(".") else "." + ext
    path = Path(root) / "color" / f"{frame}{ext}"
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if ext.lower() in (".jpg", ".jpeg") else None
    _imwrite(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)  # cv2 files are BGR
    return path


def write_depth(root: str | Path, frame: str, depth: np.ndarray) -> Path:
    """depth: [H, W] float metres (0 = invalid) or already uint16 millimetres."""
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth frame {frame}: expected [H, W], got {depth.shape}")
    if depth.dtype != np.uint16:
        mm = np.round(np.nan_to_num(depth.astype(np.float64), nan=0.0, posinf=0.0) * DEPTH_SCALE)
        depth = np.clip(mm, 0, np.iinfo(np.uint16).max).astype(np.uint16)
    path = Path(root) / "depth" / f"{frame}.png"
    _imwrite(path, depth)
    return path


def write_label(path: str | Path, labels: np.ndarray) -> Path:
    """labels: [H, W] non-negative ints -> single-channel uint16 PNG (8-bit would overflow)."""
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"{path}: label map must be [H, W], got {labels.shape}")
    if labels.size and (labels.min() < 0 or labels.max() > np.iinfo(np.uint16).max):
        raise ValueError(f"{path}: label ids must lie in [0, 65535], got "
                         f"[{labels.min()}, {labels.max()}]")
    path = Path(path)
    _imwrite(path, labels.astype(np.uint16))
    return path


def write_pose(root: str | Path, frame: str, c2w: np.ndarray) -> Path:
    """c2w: [4, 4] camera-to-world (OpenCV camera axes), written as ScanNet's text matrix."""
    c2w = np.asarray(c2w, dtype=np.float64)
    if c2w.shape != (4, 4):
        raise ValueError(f"pose frame {frame}: expected [4, 4], got {c2w.shape}")
    path = _ensure_parent(Path(root) / "pose" / f"{frame}.txt")
    np.savetxt(path, c2w, fmt="%.9f")
    return path


def _as_4x4(K: np.ndarray) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape == (4, 4):
        return K
    if K.shape != (3, 3):
        raise ValueError(f"intrinsics must be [3, 3] or [4, 4], got {K.shape}")
    out = np.eye(4)
    out[:3, :3] = K
    return out


def write_intrinsics(root: str | Path, K_color: np.ndarray, K_depth: np.ndarray | None = None) -> None:
    """K_*: [3, 3] (or [4, 4]) pixel intrinsics at each modality's own resolution.

    Stored 4x4 like ScanNet; K_depth defaults to K_color (same sensor resolution).
    """
    folder = Path(root) / "intrinsic"
    folder.mkdir(parents=True, exist_ok=True)
    np.savetxt(folder / "intrinsic_color.txt", _as_4x4(K_color), fmt="%.9f")
    np.savetxt(folder / "intrinsic_depth.txt", _as_4x4(K_color if K_depth is None else K_depth),
               fmt="%.9f")


def write_classes(root: str | Path, classes: ClassTable) -> Path:
    path = _ensure_parent(Path(root) / "classes.json")
    classes.save(path)
    return path


def write_splits(root: str | Path, train: list[str], test: list[str]) -> Path:
    path = _ensure_parent(Path(root) / "splits.json")
    path.write_text(json.dumps({"train": [str(f) for f in train], "test": [str(f) for f in test]},
                               indent=1))
    return path


def write_frame(root: str | Path, frame: str, *, color: np.ndarray | None = None,
                depth: np.ndarray | None = None, c2w: np.ndarray | None = None,
                pseudo_semantic: np.ndarray | None = None, pseudo_instance: np.ndarray | None = None,
                gt_semantic: np.ndarray | None = None, gt_instance: np.ndarray | None = None,
                color_ext: str = ".png") -> None:
    """Write whichever modalities of one frame are given (None = leave that file out)."""
    root = Path(root)
    frame = str(frame)
    if color is not None:
        write_color(root, frame, color, ext=color_ext)
    if depth is not None:
        write_depth(root, frame, depth)
    if c2w is not None:
        write_pose(root, frame, c2w)
    for folder, labels in (("pseudo_semantic", pseudo_semantic), ("pseudo_instance", pseudo_instance),
                           ("gt_semantic", gt_semantic), ("gt_instance", gt_instance)):
        if labels is not None:
            write_label(root / folder / f"{frame}.png", labels)
