"""preview/mosaic.png: a few labelled frames, the masks over the images (look before you train)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from psplat.core.viz import label_colors


def overlay(rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.55) -> np.ndarray:
    """rgb [H, W, 3] uint8, labels [H, W] ints -> the labels' colours blended over the image."""
    colours = label_colors(int(labels.max()) + 1 if labels.size else 1)[labels]
    blended = (1 - alpha) * rgb.astype(np.float32) + alpha * colours.astype(np.float32)
    out = np.where((labels > 0)[..., None], blended, rgb.astype(np.float32) * 0.5)
    edges = cv2.morphologyEx(labels.astype(np.uint16), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    out[edges] = 255  # segment outlines
    return out.astype(np.uint8)


def preview_tile(frame: str, rgb: np.ndarray, semantic: np.ndarray, instance: np.ndarray,
                 max_width: int) -> np.ndarray:
    """[h, 3w, 3]: image | semantic overlay | instance overlay, captioned with the frame name."""
    h, w = semantic.shape
    if rgb.shape[:2] != (h, w):
        rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
    tile = np.concatenate([rgb, overlay(rgb, semantic), overlay(rgb, instance)], axis=1)
    if tile.shape[1] > max_width * 3:
        scale = max_width * 3 / tile.shape[1]
        tile = cv2.resize(tile, (max_width * 3, max(1, round(tile.shape[0] * scale))),
                          interpolation=cv2.INTER_NEAREST)
    n_sem = len(np.unique(semantic[semantic > 0]))
    n_inst = len(np.unique(instance[instance > 0]))
    # The caption goes in a strip above the panels, sized to the tile, never over the image.
    scale = float(np.clip(tile.shape[1] / 900, 0.3, 0.6))
    bar = np.zeros((int(32 * scale) + 4, tile.shape[1], 3), np.uint8)
    cv2.putText(bar, f"frame {frame}: {n_sem} classes, {n_inst} things", (3, int(24 * scale) + 1),
                cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return np.concatenate([bar, tile], axis=0)


def write_mosaic(path: Path, tiles: list[np.ndarray], columns: int) -> Path:
    """Tiles (same size) in a grid of `columns`, written as an RGB PNG."""
    if not tiles:
        raise ValueError("no tiles for the preview mosaic")
    th, tw = tiles[0].shape[:2]
    rows = -(-len(tiles) // columns)
    grid = np.zeros((rows * th, min(columns, len(tiles)) * tw, 3), np.uint8)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        grid[r * th:(r + 1) * th, c * tw:(c + 1) * tw] = tile[:th, :tw]
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), grid[..., ::-1]):
        raise OSError(f"could not write {path}")
    return path
