"""Files named after each image's stem, shared by the COLMAP, nerfstudio and ScanNet++ readers.

Beside the images and cameras of those layouts, psplat reads (names = the image's file stem):

    <masks>/pseudo_semantic/<stem>.png   uint8/16 class ids (0 = void)
    <masks>/pseudo_instance/<stem>.png   per-frame instance ids (0 = none)
    <masks>/depth/<stem>.png             optional uint16 depth in millimetres (0 = invalid)
    <masks>/gt_semantic/<stem>.png, gt_instance/<stem>.png   optional, evaluation only
    <masks>/classes.json                 [{id, name, thing}]
    <masks>/splits.json                  optional {"train": [stems], "test": [stems]}

`<masks>` is the scene folder (`data.root`) unless a reader says otherwise.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

from psplat.data.classes import ClassTable
from psplat.data.readers.common import (
    Frame,
    FrameList,
    load_gt_maps,
    read_depth_mm,
    read_id_map,
    read_image,
    target_size,
)
from psplat.data.scene_reader import SceneFormatError, default_split


def stems_of(paths: Sequence[Path]) -> list[str]:
    stems = [Path(p).stem for p in paths]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise SceneFormatError(f"image names {dup[:5]} occur twice (psplat names frames by file stem)")
    return stems


def read_splits_by_stem(masks: Path, stems: list[str], given: tuple[list[str], list[str]] | None = None
                        ) -> tuple[list[str], list[str]]:
    """splits.json in `masks` wins; else the layout's own split (`given`); else every 5th frame."""
    path = masks / "splits.json"
    if path.is_file():
        try:
            data = json.loads(path.read_text())
            return [Path(str(f)).stem for f in data["train"]], [Path(str(f)).stem for f in data["test"]]
        except (ValueError, KeyError, TypeError) as e:
            raise SceneFormatError(f"{path}: malformed splits (expected {{\"train\": [...], \"test\": "
                                   f"[...]}} of image names): {e}") from e
    if given is not None and given[1]:
        return given
    return default_split(stems)


def has_depth_folder(masks: Path, stems: list[str], use_depth: bool | None) -> bool:
    """data.use_depth: None = use depth/ when it holds every frame; False = ignore it; True = required."""
    folder = masks / "depth"
    present = folder.is_dir() and all((folder / f"{s}.png").is_file() for s in stems)
    if use_depth and not present:
        missing = [s for s in stems if not (folder / f"{s}.png").is_file()][:5]
        raise FileNotFoundError(f"{folder}: data.use_depth=true but depth is missing for {missing} "
                                "(expected depth/<image stem>.png, uint16 mm)")
    return present if use_depth is None else bool(use_depth and present)


class StemFrames:
    """Reads frame i of `image_paths` with its masks (and depth) from `masks`."""

    def __init__(self, image_paths: Sequence[Path], masks: Path, depth: bool,
                 depth_dir: Path | None = None, depth_scale: float = 1000.0):
        self.image_paths = [Path(p) for p in image_paths]
        self.stems = stems_of(self.image_paths)
        self.masks = Path(masks)
        self.depth = depth
        self.depth_dir = Path(depth_dir) if depth_dir is not None else self.masks / "depth"
        self.depth_scale = depth_scale

    def __call__(self, i: int) -> Frame:
        stem = self.stems[i]
        depth = (read_depth_mm(self.depth_dir / f"{stem}.png", stem, self.depth_scale)
                 if self.depth else None)
        return Frame(
            rgb=read_image(self.image_paths[i], stem, "colour image"),
            depth=depth,
            pseudo_semantic=read_id_map(self.masks / "pseudo_semantic" / f"{stem}.png", stem,
                                        "pseudo semantic map"),
            pseudo_instance=read_id_map(self.masks / "pseudo_instance" / f"{stem}.png", stem,
                                        "pseudo instance map"))


def attach_stem_ground_truth(scene, fl: FrameList, masks: Path, image_size) -> None:
    """The scene's ground truth: gt_semantic/ gt_instance/<stem>.png under `masks` (when they exist)."""
    if not (masks / "gt_semantic").is_dir():
        return
    size_default = target_size(fl, image_size)

    def loader(names: list[str], size=None):
        size = tuple(size) if size else size_default
        paths = [(masks / "gt_semantic" / f"{n}.png", masks / "gt_instance" / f"{n}.png") for n in names]
        return load_gt_maps(paths, names, size, fl.classes)

    scene.ground_truth_loader = loader


def load_classes(masks: Path) -> ClassTable:
    return ClassTable.load(masks / "classes.json")


def as_c2w(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """world-to-camera rotation R [3, 3] and translation t [3] -> camera-to-world [4, 4]."""
    c2w = np.eye(4)
    c2w[:3, :3] = R.T
    c2w[:3, 3] = -R.T @ t
    return c2w
