"""Pictures: label colouring, captioned render-vs-truth panels with a class legend, and logging them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from torch import Tensor

from psplat.core.colors import colorize_labels, depth_to_uint8, label_colors  # noqa: F401  (the one colour map; re-exported)


def to_uint8(img: Tensor) -> np.ndarray:
    """[H, W, 3] float in [0, 1] -> uint8."""
    return (img.detach().clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)


#: the columns of panels/<frame>.png (psplat.predict.pipeline.panoptic_panel)
PANOPTIC_PANEL_CAPTIONS = ["render", "RGB", "semantic (ours)", "semantic (pseudo)", "semantic (GT)",
                           "instance (ours)", "instance (pseudo)", "instance (GT)"]


def view_panel(maps: dict, view: dict, class_names: list[str] | None = None) -> np.ndarray:
    """One row: render | ground-truth RGB | depth [| semantic | pseudo semantic | instance | pseudo instance],
    each tile captioned; with class_names, the class-colour legend underneath."""
    n = len(class_names) if class_names else None
    tiles = [to_uint8(maps["rgb"]), to_uint8(view["image"]), depth_to_uint8(maps["depth"])]
    names = ["render", "RGB (input)", "depth"]
    if "semantic" in maps:
        tiles += [colorize_labels(maps["semantic"], n), colorize_labels(view["pseudo_semantic"], n)]
        names += ["semantic", "pseudo semantic"]
    if "instance" in maps:
        tiles += [colorize_labels(maps["instance"]), colorize_labels(view["pseudo_instance"])]
        names += ["instance", "pseudo instance"]
    return captioned_panel(tiles, names, class_names if "semantic" in maps else None)


# ------------------------------------------------------------------ captions and legend
# Drawn with OpenCV's Hershey font (no font files needed); written here as no library lays out
# a captioned image strip.
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX
_TEXT_H = 16


def _text(img: np.ndarray, text: str, x: int, y: int, scale: float = 0.4, color=(255, 255, 255)) -> None:
    import cv2

    cv2.putText(img, text, (x, y), _FONT, scale, color, 1, cv2.LINE_AA)


def _fit(text: str, width: int, scale: float = 0.4) -> str:
    """Shorten text until it fits width pixels."""
    import cv2

    while text and cv2.getTextSize(text, _FONT, scale, 1)[0][0] > width - 4:
        text = text[:-2] + "." if len(text) > 2 else ""
    return text


def caption_row(tiles: list[np.ndarray], names: list[str]) -> np.ndarray:
    """[H, W_i, 3] uint8 tiles -> one row with each tile's name in a strip above it."""
    if len(tiles) != len(names):
        raise ValueError(f"{len(tiles)} tiles but {len(names)} captions")
    out = []
    for tile, name in zip(tiles, names):
        head = np.full((_TEXT_H + 4, tile.shape[1], 3), 32, np.uint8)
        _text(head, _fit(name, tile.shape[1]), 3, _TEXT_H - 1)
        out.append(np.concatenate([head, tile], axis=0))
    return np.concatenate(out, axis=1)


def class_legend(class_names: list[str], width: int, colors: np.ndarray | None = None) -> np.ndarray:
    """A strip [h, width, 3] of colour swatches and names of classes 1.. (void is black)."""
    colors = label_colors(len(class_names)) if colors is None else colors
    cell = 96
    per_row = max(1, width // cell)
    items = list(range(1, len(class_names)))
    rows = max(1, -(-len(items) // per_row))
    img = np.full((rows * (_TEXT_H + 2) + 2, width, 3), 32, np.uint8)
    for k, c in enumerate(items):
        x, y = (k % per_row) * cell + 3, (k // per_row) * (_TEXT_H + 2) + 2
        img[y + 2:y + _TEXT_H - 2, x:x + 12] = colors[c]
        _text(img, _fit(class_names[c], cell - 16), x + 15, y + _TEXT_H - 4)
    return img


def captioned_panel(tiles: list[np.ndarray], names: list[str], class_names: list[str] | None = None
                    ) -> np.ndarray:
    """Captioned row of tiles, with the class legend under it when class_names are given."""
    row = caption_row(tiles, names)
    if not class_names:
        return row
    return np.concatenate([row, class_legend(class_names, row.shape[1])], axis=0)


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
