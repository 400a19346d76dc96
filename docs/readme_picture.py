"""The README's picture: render | semantic | instance | ground truth of a finished run.

    python docs/readme_picture.py <run> docs/readme_panels.png [--frames 2,7] [--scale 2]

Reads the run's panels/<frame>.png (the columns of psplat.core.viz.PANOPTIC_PANEL_CAPTIONS) and
predictions/ (tile size, class names), keeps the render, our semantic and instance maps and the
ground truth's, one row per frame, and writes them as one captioned strip with the class legend.
How docs/readme_panels.png was made: README.md, "What it is".
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from psplat.core.viz import PANOPTIC_PANEL_CAPTIONS, caption_row, class_legend, save_png

# panel column -> caption in the README's strip
KEEP = {"render": "render", "semantic (ours)": "semantic", "instance (ours)": "instance",
        "semantic (GT)": "ground truth: semantic", "instance (GT)": "ground truth: instance"}
HEADER_PX = 20  # caption strip above each tile (psplat.core.viz.caption_row: _TEXT_H + 4)


def panel_tiles(panel: np.ndarray, tile_hw: tuple[int, int]) -> dict[str, np.ndarray]:
    """panels/<frame>.png [H_panel, 8 W, 3] -> {caption: [H, W, 3] tile} of the kept columns."""
    h, w = tile_hw
    n = len(PANOPTIC_PANEL_CAPTIONS)
    if panel.shape[1] != n * w or panel.shape[0] < HEADER_PX + h:
        raise ValueError(f"panel of shape {panel.shape} is not {n} tiles of {h}x{w} under a "
                         f"{HEADER_PX}-px caption")
    col = {name: i for i, name in enumerate(PANOPTIC_PANEL_CAPTIONS)}
    return {name: panel[HEADER_PX:HEADER_PX + h, col[name] * w:(col[name] + 1) * w] for name in KEEP}


def compose(run: Path, frames: list[str] | None, scale: int) -> np.ndarray:
    panels_dir, pred = run / "panels", run / "predictions"
    names = frames or sorted((p.stem for p in panels_dir.glob("*.png")), key=lambda s: (len(s), s))
    if not names:
        raise FileNotFoundError(f"{panels_dir}: no panels (train with eval.panel_frames >= 1)")
    classes = [c["name"] for c in sorted(json.loads((pred / "classes.json").read_text()),
                                         key=lambda c: c["id"])]
    rows = []
    for name in names:
        gt_path, panel_path = pred / "gt_semantics" / f"{name}.png", panels_dir / f"{name}.png"
        for p in (gt_path, panel_path):
            if not p.exists():
                raise FileNotFoundError(f"{p}: frame {name} has no {p.parent.name} image")
        gt = cv2.imread(str(gt_path), cv2.IMREAD_UNCHANGED)
        panel = cv2.imread(str(panel_path))[..., ::-1]
        tiles = panel_tiles(panel, gt.shape[:2])
        big = [cv2.resize(t, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
               for t in tiles.values()]
        captions = [KEEP[c] for c in tiles]
        captions[0] = f"render (frame {name})"
        rows.append(caption_row(big, captions))
    strip = np.concatenate(rows, axis=0)
    return np.concatenate([strip, class_legend(classes, strip.shape[1])], axis=0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a finished run folder (panels/, predictions/)")
    ap.add_argument("out", type=Path, help="the PNG to write")
    ap.add_argument("--frames", default=None, help="comma-separated frame names (default: every panel)")
    ap.add_argument("--scale", type=int, default=2, help="nearest-neighbour upscale of each tile")
    a = ap.parse_args(argv)
    img = compose(a.run, a.frames.split(",") if a.frames else None, a.scale)
    save_png(a.out, img)
    print(f"{a.out}: {img.shape[1]}x{img.shape[0]}, {a.out.stat().st_size / 1024:.0f} KB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
