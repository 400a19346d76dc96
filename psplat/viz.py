"""Pictures: label colouring, render-vs-truth panels, and logging them to W&B or to disk."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from torch import Tensor


def label_colors(n: int, seed: int = 7) -> np.ndarray:
    """[n, 3] uint8 distinct-ish colours; label 0 (void / no instance) is black."""
    rng = np.random.default_rng(seed)
    cols = rng.integers(40, 256, size=(n, 3)).astype(np.uint8)
    cols[0] = 0
    return cols


def colorize_labels(labels: Tensor | np.ndarray, n: int | None = None) -> np.ndarray:
    """[H, W] int labels -> [H, W, 3] uint8."""
    lab = labels.detach().cpu().numpy() if isinstance(labels, Tensor) else np.asarray(labels)
    n = int(max(n or 0, lab.max() + 1 if lab.size else 1))
    return label_colors(n)[lab]


def to_uint8(img: Tensor) -> np.ndarray:
    """[H, W, 3] float in [0, 1] -> uint8."""
    return (img.detach().clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)


def depth_to_uint8(depth: Tensor, max_depth: float | None = None) -> np.ndarray:
    d = depth.detach().cpu().float()
    m = float(max_depth or d.max().clamp_min(1e-6))
    g = (d / m).clamp(0, 1).numpy()
    return np.repeat((g * 255).astype(np.uint8)[..., None], 3, axis=-1)


def view_panel(maps: dict, view: dict) -> np.ndarray:
    """One row: render | ground-truth RGB | depth [| semantic | pseudo semantic | instance | pseudo instance]."""
    tiles = [to_uint8(maps["rgb"]), to_uint8(view["image"]), depth_to_uint8(maps["depth"])]
    if "semantic" in maps:
        tiles += [colorize_labels(maps["semantic"]), colorize_labels(view["pseudo_semantic"])]
    if "instance" in maps:
        tiles += [colorize_labels(maps["instance"]), colorize_labels(view["pseudo_instance"])]
    return np.concatenate(tiles, axis=1)


def save_png(path: str | Path, img: np.ndarray) -> None:
    import cv2

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img[..., ::-1] if img.ndim == 3 else img)


def log_panel(logger, key: str, img: np.ndarray, step: int) -> None:
    """W&B image panel where the logger is W&B; a PNG in the logger's folder otherwise."""
    from lightning.pytorch.loggers import WandbLogger

    if isinstance(logger, WandbLogger):
        logger.log_image(key=key, images=[img], step=step)
    elif getattr(logger, "log_dir", None):
        save_png(Path(logger.log_dir) / "images" / f"{key.replace('/', '_')}_{step:06d}.png", img)
