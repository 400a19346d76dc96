"""Read a scene in the ScanNet export layout (real ScanNet and the synthetic scene alike).

Layout (see `scene_writer` for the writing side):
    color/<frame>.jpg|.png, depth/<frame>.png (uint16 mm, 0 = invalid), pose/<frame>.txt (4x4 c2w,
    OpenCV camera), intrinsic/intrinsic_color.txt (4x4), pseudo_semantic/<frame>.png,
    pseudo_instance/<frame>.png (per-frame ids), gt_semantic/ + gt_instance/ (evaluation only),
    classes.json, splits.json (optional).

Conventions:
  * The frame list is the integer-named files in color/, sorted numerically.
  * The output resolution is `image_size` = (width, height) or the colour images' own size.
    Colour is resized with area (downscale) / linear (upscale) filtering; depth and labels of
    any other size (ScanNet depth is 640x480 next to 1296x968 colour) with nearest neighbour.
    K is the colour intrinsics scaled to the output size (pixel centres at +0.5, so continuous
    pixel coordinates scale exactly by width/height ratios).
  * Frames whose pose has non-finite entries (ScanNet marks lost tracking with -inf) are
    skipped with a warning; everything else that is wrong raises, naming file and frame, before
    any training starts (the checks live in `psplat.data.checks`): corrupt images, depth/label
    maps of another size than their colour frame (smaller ones of the same aspect ratio only with
    `lower_res_maps=True`), non-rigid poses, bad intrinsics, a frame missing from one folder
    (without splits.json), duplicate or empty splits, and the test frames' ground truth.
  * Without splits.json, frames at index % 5 == 2 (in the full, numerically sorted frame
    list) are held out for test: every test view then has two training views on each side
    along the capture path, and skipping a bad frame never shifts the others' split.

Ground truth is read by `load_ground_truth`, separately, so a training loop that only holds a
`SceneData` cannot touch it by accident.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import torch
from torch import Tensor

from psplat.data import checks
from psplat.data.checks import COLOR_EXTS, SceneFormatError
from psplat.data.classes import ClassTable
from psplat.data.frames import FrameBuffer, FrameStack
from psplat.data.scene_writer import DEPTH_SCALE

TEST_EVERY = 5
TEST_OFFSET = 2
# Per-frame files besides color/ (folder, suffix); gt_* are checked for the test frames only.
FRAME_FOLDERS = (("depth", ".png"), ("pose", ".txt"), ("pseudo_semantic", ".png"), ("pseudo_instance", ".png"))


@dataclass
class SceneData:
    root: Path
    frame_names: list[str]  # F frames actually loaded (non-finite poses skipped)
    # The four per-pixel stacks are held compactly (psplat.data.frames.FrameStack: uint8 RGB,
    # uint16 mm depth, uint8/16 ids) and indexing converts: scene.images[i] is a float tensor.
    images: FrameStack  # [F, H, W, 3] read as float32 in [0, 1]
    depths: FrameStack  # [F, H, W] read as float32 metres, 0 = invalid (all 0 without depth)
    c2w: Tensor  # [F, 4, 4] float32 camera-to-world (OpenCV camera axes)
    K: Tensor  # [F, 3, 3] float32 intrinsics at the loaded resolution (pixel centres at +0.5)
    pseudo_semantic: FrameStack  # [F, H, W] read as int64 class ids (0 = void)
    pseudo_instance: FrameStack  # [F, H, W] read as int64 per-frame instance ids (0 = none)
    classes: ClassTable
    train_ids: list[int]  # indices into the loaded frames
    test_ids: list[int]
    has_depth: bool = True  # False: no sensor depth (depth losses off, warp on rendered depth)
    points: Tensor | None = None  # [P, 3] sparse world points (e.g. COLMAP), for initialisation
    point_colors: Tensor | None = None  # [P, 3] float32 in [0, 1]
    # The pseudo masks as read, when a check (mask_repair.depth_tol) changed the training copy above:
    # what the pseudo/ figures score (the segmenter's masks, not what training saw).
    pseudo_semantic_as_read: FrameStack | None = None
    pseudo_instance_as_read: FrameStack | None = None
    # How this scene's ground truth is read: loader(frame names, (W, H) or None) -> (semantic,
    # instance) [F, H, W] int64; the reader sets it (each layout keeps its maps elsewhere), None
    # = the scene has no ground truth. Evaluation asks the scene, never a path.
    ground_truth_loader: Callable[[list[str], tuple[int, int] | None], tuple[Tensor, Tensor]] | None = None

    def load_ground_truth(self, frame_ids: list[int], image_size: tuple[int, int] | None = None
                          ) -> tuple[Tensor, Tensor]:
        """(gt_semantic, gt_instance) [F, H, W] int64 of the frames (indices into this scene),
        at image_size = (W, H) or the loader's default size."""
        if self.ground_truth_loader is None:
            raise ValueError(f"{self.root}: this scene has no ground truth to score against")
        return self.ground_truth_loader([self.frame_names[i] for i in frame_ids], image_size)

    @property
    def height(self) -> int:
        return int(self.images.shape[1])

    @property
    def width(self) -> int:
        return int(self.images.shape[2])

    @property
    def num_frames(self) -> int:
        return int(self.images.shape[0])


def replace_training_masks(scene, semantic_raw: np.ndarray, instance_raw: np.ndarray) -> None:
    """Swap in checked copies [F, H, W] of the pseudo stacks (same dtypes as the stacks' raw
    arrays) for training, keeping the masks as read for the `pseudo/` figures the first time any
    check (mask_repair.depth_tol, mask_repair.view_vote) changes them."""
    if scene.pseudo_semantic_as_read is None:
        scene.pseudo_semantic_as_read, scene.pseudo_instance_as_read = scene.pseudo_semantic, scene.pseudo_instance
    scene.pseudo_semantic = FrameStack(semantic_raw, scene.pseudo_semantic.dtype, scene.pseudo_semantic.scale)
    scene.pseudo_instance = FrameStack(instance_raw, scene.pseudo_instance.dtype, scene.pseudo_instance.scale)


# ----------------------------------------------------------------------------- file discovery

def list_frames(root: str | Path) -> list[str]:
    """Integer frame names found in <root>/color, sorted numerically ("2" before "10")."""
    folder = Path(root) / "color"
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: colour folder not found (expected color/<frame>.jpg|.png)")
    names = {p.stem for p in folder.iterdir() if p.suffix.lower() in COLOR_EXTS}
    bad = sorted(n for n in names if not n.isdigit())
    if bad:
        raise SceneFormatError(f"{folder}: frame names must be integers, got {bad[:5]}")
    if not names:
        raise FileNotFoundError(f"{folder}: no colour frames (expected <frame>.jpg|.png)")
    return sorted(names, key=int)


def _color_path(root: Path, frame: str) -> Path:
    return checks.find_color_file(root, frame)  # two colour files for one frame raise


def _require(path: Path, frame: str, what: str) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} of frame {frame} not found")
    return path


def _imread(path: Path, frame: str, what: str, flags: int) -> np.ndarray:
    _require(path, frame, what)
    # Strict: a truncated or damaged JPEG/PNG raises instead of giving grey rows.
    return checks.decode_image_strict(path, flags, what, frame)


# ----------------------------------------------------------------------------- per-file readers

def read_color(root: Path, frame: str) -> np.ndarray:
    """-> [H, W, 3] uint8 RGB."""
    path = _color_path(root, frame)
    image = _imread(path, frame, "colour image", cv2.IMREAD_COLOR)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_depth(root: Path, frame: str) -> np.ndarray:
    """-> [H, W] float32 metres, 0 = invalid."""
    path = root / "depth" / f"{frame}.png"
    depth = _imread(path, frame, "depth image", cv2.IMREAD_UNCHANGED)
    if depth.ndim != 2 or depth.dtype != np.uint16:
        raise SceneFormatError(f"{path}: depth of frame {frame} must be single-channel uint16 "
                               f"millimetres, got dtype {depth.dtype} shape {depth.shape}")
    return depth.astype(np.float32) / DEPTH_SCALE


def read_label(path: Path, frame: str, what: str) -> np.ndarray:
    """-> [H, W] int64.  8- and 16-bit single-channel PNGs both give their raw ids."""
    labels = _imread(path, frame, what, cv2.IMREAD_UNCHANGED)  # never let cv2 convert to 8-bit BGR
    if labels.ndim != 2 or labels.dtype not in (np.uint8, np.uint16):
        raise SceneFormatError(f"{path}: {what} of frame {frame} must be a single-channel 8/16-bit "
                               f"id map, got dtype {labels.dtype} shape {labels.shape}")
    return labels.astype(np.int64)


def read_pose(root: Path, frame: str) -> np.ndarray:
    """-> [4, 4] float64 camera-to-world (may hold non-finite values; the caller decides)."""
    path = _require(root / "pose" / f"{frame}.txt", frame, "camera-to-world pose")
    try:
        pose = np.loadtxt(path, dtype=np.float64)
    except ValueError as e:
        raise SceneFormatError(f"{path}: unreadable pose of frame {frame}: {e}") from e
    if pose.shape != (4, 4):
        raise SceneFormatError(f"{path}: pose of frame {frame} must be a 4x4 matrix, got {pose.shape}")
    return pose


def read_intrinsics(root: str | Path, which: str = "color") -> np.ndarray:
    """-> [3, 3] float64 from intrinsic/intrinsic_<which>.txt (4x4 or 3x3 in the file)."""
    path = Path(root) / "intrinsic" / f"intrinsic_{which}.txt"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {which} intrinsics not found (expected a 4x4 matrix)")
    try:
        K = np.loadtxt(path, dtype=np.float64)
    except ValueError as e:
        raise SceneFormatError(f"{path}: unreadable intrinsics: {e}") from e
    if K.shape not in ((3, 3), (4, 4)) or not np.isfinite(K).all():
        raise SceneFormatError(f"{path}: intrinsics must be a finite 3x3 or 4x4 matrix, got {K.shape}")
    return K[:3, :3].copy()


# ----------------------------------------------------------------------------- checks and resizing

class _SizeCheck:
    """Remembers the first frame's size per modality and rejects frames that disagree."""

    def __init__(self):
        self._expected: dict[str, tuple[tuple[int, int], str]] = {}

    def __call__(self, what: str, array: np.ndarray, path: Path, frame: str) -> None:
        size = (int(array.shape[1]), int(array.shape[0]))  # (width, height)
        if what not in self._expected:
            self._expected[what] = (size, frame)
            return
        expected, first = self._expected[what]
        if size != expected:
            raise SceneFormatError(f"{path}: {what} of frame {frame} is {size[0]}x{size[1]} (WxH) but "
                                   f"frame {first}'s is {expected[0]}x{expected[1]}")


_check_ids = checks.check_class_ids


def _resize_nearest(array: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if (array.shape[1], array.shape[0]) == size:
        return array
    # cv2 cannot resize int64; the ids fit in int32 (read from <=16-bit PNGs).
    dtype = array.dtype
    work = array.astype(np.int32) if dtype == np.int64 else array
    # NEAREST_EXACT samples at pixel centres (plain NEAREST is biased by half a source pixel).
    return cv2.resize(work, size, interpolation=cv2.INTER_NEAREST_EXACT).astype(dtype)


def _resize_color(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if (rgb.shape[1], rgb.shape[0]) == size:
        return rgb
    shrinking = size[0] < rgb.shape[1] or size[1] < rgb.shape[0]
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)


def scale_intrinsics(K: np.ndarray, from_size: tuple[int, int], to_size: tuple[int, int]) -> np.ndarray:
    """K: [3, 3] for an image of from_size (W, H) -> K for to_size (pixel centres at +0.5)."""
    sx, sy = to_size[0] / from_size[0], to_size[1] / from_size[1]
    out = np.array(K, dtype=np.float64)
    out[0, :] *= sx
    out[1, :] *= sy
    return out


# ----------------------------------------------------------------------------- splits

def default_split(frame_names: list[str]) -> tuple[list[str], list[str]]:
    """Hold out frames at index % 5 == 2 of the numerically sorted list -> (train, test) names."""
    test = [f for i, f in enumerate(frame_names) if i % TEST_EVERY == TEST_OFFSET]
    held = set(test)
    return [f for f in frame_names if f not in held], test


def read_splits(root: Path, all_frames: list[str]) -> tuple[list[str], list[str]]:
    """(train, test) frame names from splits.json, or `default_split` when it is absent."""
    path = root / "splits.json"
    if not path.is_file():
        # The default split is by position: a frame missing from one folder would shift it.
        checks.check_frame_sets(root, FRAME_FOLDERS, all_frames)
        return default_split(all_frames)
    try:
        data = json.loads(path.read_text())
        train, test = [str(f) for f in data["train"]], [str(f) for f in data["test"]]
    except (ValueError, KeyError, TypeError) as e:
        raise SceneFormatError(f"{path}: malformed splits (expected {{\"train\": [...], "
                               f"\"test\": [...]}} of frame names): {e}") from e
    known = set(all_frames)
    for part, names in (("train", train), ("test", test)):
        missing = [f for f in names if f not in known]
        if missing:
            raise SceneFormatError(f"{path}: {part} split names frame(s) {missing[:5]} that do not "
                                   f"exist in {root / 'color'}")
    checks.check_split_lists(train, test, path)
    both = set(train) & set(test)
    if both:
        raise SceneFormatError(f"{path}: frame(s) {sorted(both, key=int)[:5]} are in both splits")
    return train, test


# ----------------------------------------------------------------------------- public API

def _target_size(root: Path, frames: list[str], image_size: tuple[int, int] | None) -> tuple[int, int]:
    if image_size is not None:
        w, h = int(image_size[0]), int(image_size[1])
        if w <= 0 or h <= 0:
            raise ValueError(f"image_size must be positive (width, height), got {image_size}")
        return w, h
    rgb = read_color(root, frames[0])
    return int(rgb.shape[1]), int(rgb.shape[0])


def load_scene(root: str | Path, image_size: tuple[int, int] | None = None,
               lower_res_maps: bool = False, check_ground_truth: bool = True,
               frame_stride: int = 1) -> SceneData:
    """Load every frame with a finite pose; image_size = (width, height) or None (colour's size).

    lower_res_maps: accept depth / label maps smaller than their colour frame with the same
    aspect ratio (e.g. ScanNet's 640x480 depth beside 1296x968 colour); off, they must match.
    check_ground_truth: when gt_semantic/ or gt_instance/ exists, read and check the test frames'
    ground truth now (present, readable, right size and class range) rather than after training;
    the maps are not kept.
    """
    root = checks.check_scene_root(root)
    classes = ClassTable.load(root / "classes.json")
    all_frames = list_frames(root)
    train_names, test_names = read_splits(root, all_frames)
    all_frames = all_frames[::max(int(frame_stride), 1)]  # data.frame_stride: every n-th frame
    K_color = read_intrinsics(root, "color")
    K_path = root / "intrinsic" / "intrinsic_color.txt"

    poses, kept, skipped = [], [], []
    for frame in all_frames:
        pose = read_pose(root, frame)
        if np.isfinite(pose).all():
            checks.check_pose(pose, root / "pose" / f"{frame}.txt", frame)
            poses.append(pose)
            kept.append(frame)
        else:
            skipped.append(frame)
    if skipped:
        warnings.warn(f"{root}: skipping {len(skipped)} frame(s) with non-finite poses: "
                      f"{', '.join(skipped)}", stacklevel=2)
    if not kept:
        raise SceneFormatError(f"{root}: no frame has a finite pose")
    index = {f: i for i, f in enumerate(kept)}
    splits_src = root / "splits.json" if (root / "splits.json").is_file() else f"{root} (default split)"
    for part, names in (("train", train_names), ("test", test_names)):
        if not any(f in index for f in names):
            stride = f", data.frame_stride={frame_stride} keeps every {frame_stride}th" if frame_stride > 1 else ""
            raise SceneFormatError(f"{splits_src}: the {part} split is empty after skipping frames with "
                                   f"non-finite poses ({len(names)} listed, skipped: {', '.join(skipped) or 'none'}"
                                   f"{stride})")

    size = _target_size(root, kept, image_size)
    check = _SizeCheck()
    buffer = FrameBuffer(len(kept), size)  # filled per frame: never the scene at full size
    color_size = None
    for frame in kept:
        rgb = read_color(root, frame)
        check("colour image", rgb, _color_path(root, frame), frame)
        if color_size is None:
            color_size = (rgb.shape[1], rgb.shape[0])
            checks.check_intrinsics(K_color, K_path, color_size)
        depth_path = root / "depth" / f"{frame}.png"
        depth = read_depth(root, frame)
        check("depth image", depth, depth_path, frame)
        checks.check_map_size(depth, color_size, depth_path, frame, "depth image", lower_res_maps)
        labels_of = {}
        for folder in ("pseudo_semantic", "pseudo_instance"):
            labels = _read_checked_labels(root, folder, frame, check, color_size, classes, lower_res_maps)
            labels_of[folder] = _resize_nearest(labels, size)
        buffer.put(index[frame], _resize_color(rgb, size), _resize_nearest(depth, size),
                   labels_of["pseudo_semantic"], labels_of["pseudo_instance"])

    test_kept = [f for f in test_names if f in index]
    if check_ground_truth and any((root / d).is_dir() for d in ("gt_semantic", "gt_instance")):
        # Fails now, not after training; the maps themselves are dropped (see module docstring).
        _read_ground_truth(root, test_kept, classes, color_size, size, lower_res_maps, keep=False)

    stacks = buffer.stacks()
    return SceneData(
        root=root,
        frame_names=kept,
        images=stacks["images"],
        depths=stacks["depths"],
        c2w=torch.from_numpy(np.stack(poses)).float(),
        K=torch.from_numpy(scale_intrinsics(K_color, color_size, size)).float()
        .expand(len(kept), 3, 3).clone(),
        pseudo_semantic=stacks["pseudo_semantic"],
        pseudo_instance=stacks["pseudo_instance"],
        classes=classes,
        train_ids=[index[f] for f in train_names if f in index],
        test_ids=[index[f] for f in test_kept],
        ground_truth_loader=partial(load_ground_truth, root),
    )


def _read_checked_labels(root: Path, folder: str, frame: str, check, color_size: tuple[int, int],
                         classes: ClassTable, lower_res_maps: bool) -> np.ndarray:
    """<root>/<folder>/<frame>.png at its own size, checked: it decodes, has the size of the
    folder's other maps (check) and of the colour frame (or a smaller one of the same aspect
    with lower_res_maps), and a *_semantic map uses only class ids of the table."""
    path = root / folder / f"{frame}.png"
    labels = read_label(path, frame, folder.replace("_", " ") + " map")
    check(folder, labels, path, frame)
    checks.check_map_size(labels, color_size, path, frame, folder, lower_res_maps)
    if folder.endswith("_semantic"):
        _check_ids(labels, classes, path, frame)
    return labels


def _read_ground_truth(root: Path, frame_names: list[str], classes: ClassTable,
                       color_size: tuple[int, int], size: tuple[int, int],
                       lower_res_maps: bool, keep: bool = True) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """gt_semantic / gt_instance maps of the named frames, checked and resized to size (W, H).

    keep=False only checks (600 test frames of int64 maps would hold ~0.7 GB for nothing)."""
    check = _SizeCheck()
    sems, insts = [], []
    for frame in frame_names:
        for folder, out in (("gt_semantic", sems), ("gt_instance", insts)):
            labels = _read_checked_labels(root, folder, frame, check, color_size, classes, lower_res_maps)
            if keep:
                out.append(_resize_nearest(labels, size))
    return sems, insts


def load_ground_truth(root: str | Path, frame_names: list[str],
                      image_size: tuple[int, int] | None = None,
                      lower_res_maps: bool = True) -> tuple[Tensor, Tensor]:
    """-> (gt_semantic [F, H, W] int64, gt_instance [F, H, W] int64) for the named frames.

    Resized (nearest) to image_size = (width, height) or the colour images' own size, so the
    maps line up with `load_scene(root, image_size)`.  `load_scene` already held the test frames'
    ground truth to its own `lower_res_maps` rule; the evaluator, which does not know that
    setting, reads with the lenient one (smaller maps of the colour aspect ratio are fine).
    """
    frame_names = [str(f) for f in frame_names]
    root = Path(root)
    if not frame_names:
        raise ValueError("load_ground_truth needs at least one frame name")
    classes = ClassTable.load(root / "classes.json")
    rgb = read_color(root, frame_names[0])
    color_size = (int(rgb.shape[1]), int(rgb.shape[0]))
    size = _target_size(root, frame_names, image_size)
    sems, insts = _read_ground_truth(root, frame_names, classes, color_size, size, lower_res_maps)
    return torch.from_numpy(np.stack(sems)), torch.from_numpy(np.stack(insts))
