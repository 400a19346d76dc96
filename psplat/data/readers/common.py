"""What every reader shares: the per-frame record, pixel-centre conversion, resizing to the
training size into compact storage, frame selection, and the ground-truth hook.

A reader lists its frames (names, poses, intrinsics at the colour image's own size, in psplat's
conventions) and hands `assemble` a function that reads one frame; `assemble` resizes each frame
to `data.image_size` as it arrives (colour area/linear, depth and labels nearest neighbour) and
stores it compactly (`psplat.data.frames`), so no reader ever holds the scene at full size.

Conventions every reader converts to (and says how, in its module docstring):
  * camera-to-world poses with OpenCV camera axes (x right, y down, z forward), metres;
  * K [3, 3] for pixel centres at (u + 0.5, v + 0.5), psplat's and gsplat's convention.
    Layouts whose calibration puts pixel centres at integer coordinates (ScanNet's SensReader
    export, Panoptic Lifting's ray grid, OpenCV calibration) get cx, cy + 0.5 (`integer_to_half`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np
import torch

from psplat.data import checks
from psplat.data.classes import ClassTable
from psplat.data.frames import FrameBuffer
from psplat.data.scene_reader import SceneData, SceneFormatError, scale_intrinsics

log = logging.getLogger("psplat")


# ----------------------------------------------------------------------------- pixel centres

def integer_to_half(K: np.ndarray) -> np.ndarray:
    """K with pixel centres at integers (OpenCV / ScanNet) -> K with centres at +0.5 (psplat)."""
    out = np.array(K, dtype=np.float64)
    out[0, 2] += 0.5
    out[1, 2] += 0.5
    return out


def half_to_integer(K: np.ndarray) -> np.ndarray:
    """The inverse of `integer_to_half` (what a ScanNet-layout writer stores)."""
    out = np.array(K, dtype=np.float64)
    out[0, 2] -= 0.5
    out[1, 2] -= 0.5
    return out


def opengl_to_opencv(c2w: np.ndarray) -> np.ndarray:
    """c2w with OpenGL/Blender camera axes (x right, y up, z back: nerfstudio, Instant-NGP) ->
    OpenCV axes (y down, z forward): flip the camera's y and z columns.  The world frame is
    unchanged; getting this wrong renders the scene upside down and from behind."""
    out = np.array(c2w, dtype=np.float64)
    out[:3, 1:3] *= -1.0
    return out


# ----------------------------------------------------------------------------- resizing

def resize_color(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """[H, W, 3] uint8 -> size (W, H): area filter when shrinking, linear when enlarging."""
    if (rgb.shape[1], rgb.shape[0]) == tuple(size):
        return rgb
    shrinking = size[0] < rgb.shape[1] or size[1] < rgb.shape[0]
    return cv2.resize(rgb, tuple(size), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)


def resize_nearest(array: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """[H, W] depth or ids -> size (W, H), nearest neighbour sampled at pixel centres."""
    if (array.shape[1], array.shape[0]) == tuple(size):
        return array
    dtype = array.dtype
    work = array.astype(np.int32) if dtype in (np.int64, np.uint32) else array  # cv2 has no int64
    return cv2.resize(work, tuple(size), interpolation=cv2.INTER_NEAREST_EXACT).astype(dtype)


# ----------------------------------------------------------------------------- reading files

def read_image(path: Path, frame: str, what: str) -> np.ndarray:
    """Colour file -> [H, W, 3] uint8 RGB (strict decode: a damaged file raises)."""
    bgr = checks.decode_image_strict(path, cv2.IMREAD_COLOR, what, frame)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_id_map(path: Path, frame: str, what: str) -> np.ndarray:
    """Single-channel 8/16-bit PNG (or 32-bit TIFF) of ids -> [H, W] int64, never truncated."""
    labels = checks.decode_image_strict(path, cv2.IMREAD_UNCHANGED, what, frame)
    if labels.ndim != 2 or labels.dtype not in (np.uint8, np.uint16, np.int32, np.uint32):
        raise SceneFormatError(f"{path}: {what} of frame {frame} must be a single-channel integer id "
                               f"map, got dtype {labels.dtype} shape {labels.shape}")
    return labels.astype(np.int64)


def read_depth_mm(path: Path, frame: str, scale: float = 1000.0) -> np.ndarray:
    """uint16 depth PNG (units of 1/scale m, 0 = invalid) -> [H, W] float32 metres."""
    depth = checks.decode_image_strict(path, cv2.IMREAD_UNCHANGED, "depth image", frame)
    if depth.ndim != 2 or depth.dtype != np.uint16:
        raise SceneFormatError(f"{path}: depth of frame {frame} must be single-channel uint16 "
                               f"(1/{scale:g} m), got dtype {depth.dtype} shape {depth.shape}")
    return depth.astype(np.float32) / scale


def per_frame_compact_ids(instance: np.ndarray) -> np.ndarray:
    """[H, W] ids -> the same segments with ids 1..n in order of first id (0 stays 0).

    psplat's pseudo instance ids are per frame (matched to queries frame by frame), so ids that
    are unique over a whole sequence (Panoptic Lifting's m2f_instance) carry nothing more per
    frame; renumbering keeps them storable in uint16 whatever their width on disk.
    """
    ids, inverse = np.unique(instance, return_inverse=True)
    ranks = np.arange(len(ids)) + (0 if ids[0] == 0 else 1)
    return ranks[inverse].reshape(instance.shape)


# ----------------------------------------------------------------------------- frame selection

def select_frames(names: Sequence[str], stride: int) -> list[str]:
    """Every `stride`-th frame of the capture order (data.frame_stride)."""
    stride = int(stride or 1)
    if stride < 1:
        raise ValueError(f"data.frame_stride must be >= 1, got {stride}")
    return list(names)[::stride]


def blur_score(gray: np.ndarray) -> float:
    """Panoptic Lifting's compute_blur_score_opencv: 1 - var(Laplacian) / sqrt(H W) (lower = sharper)."""
    lap = cv2.Laplacian(gray, cv2.CV_32F)
    return float(1.0 - np.var(lap) / np.sqrt(gray.shape[0] * gray.shape[1]))


def sharpest_in_windows(paths: Sequence[Path], window: int) -> list[int]:
    """Indices of the sharpest frame in each run of `window` frames (Panoptic Lifting's
    get_keyframe_indices; data.sharpest_of=<window>); reads every colour image once, in grey."""
    scores = []
    for p in paths:
        gray = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            raise SceneFormatError(f"{p}: unreadable colour image (for data.sharpest_of)")
        scores.append(blur_score(gray))
    return [i + int(np.argmin(scores[i:i + window])) for i in range(0, len(scores), window)]


# ----------------------------------------------------------------------------- the frame record

@dataclass
class Frame:
    """One frame as read from disk, in psplat's conventions, before resizing.

    rgb [H, W, 3] uint8; depth [h, w] float32 metres or None (any size of the colour's aspect);
    pseudo_semantic / pseudo_instance [h, w] int64 (any size of the colour's aspect).
    """

    rgb: np.ndarray
    depth: np.ndarray | None
    pseudo_semantic: np.ndarray
    pseudo_instance: np.ndarray


@dataclass
class FrameList:
    """What a reader knows before reading any pixel: names (capture order), c2w [F, 4, 4] OpenCV,
    K [F, 3, 3] (pixel centres +0.5) at each colour image's own size `color_sizes` [(W, H)]."""

    root: Path
    names: list[str]
    c2w: np.ndarray
    K: np.ndarray
    color_sizes: list[tuple[int, int]]
    classes: ClassTable
    train: list[str]
    test: list[str]
    has_depth: bool
    points: np.ndarray | None = None  # [P, 3] sparse world points (COLMAP), same world frame as c2w
    point_colors: np.ndarray | None = None  # [P, 3] float in [0, 1]
    notes: list[str] = field(default_factory=list)  # what the reader converted, for the log
    color_paths: list[Path] | None = None  # for data.sharpest_of


def check_frame_list(fl: FrameList, source: str) -> None:
    """Shared checks (psplat.data.checks) on poses, intrinsics and splits before any pixel is read."""
    for name, c2w, K, size in zip(fl.names, fl.c2w, fl.K, fl.color_sizes):
        checks.check_pose(c2w, f"{source} (frame {name})", name)
        checks.check_intrinsics(K, f"{source} (frame {name})", size)
    checks.check_split_lists(fl.train, fl.test, source)
    known = set(fl.names)
    for part, names in (("train", fl.train), ("test", fl.test)):
        unknown = [n for n in names if n not in known]
        if unknown:
            raise SceneFormatError(f"{source}: {part} split names frame(s) {unknown[:5]} that are "
                                   "not in the scene")


def target_size(fl: FrameList, image_size: Sequence[int] | None) -> tuple[int, int]:
    if image_size:
        w, h = int(image_size[0]), int(image_size[1])
        if w <= 0 or h <= 0:
            raise ValueError(f"data.image_size must be positive [width, height], got {list(image_size)}")
        return w, h
    return fl.color_sizes[0]


def assemble(fl: FrameList, read_frame: Callable[[int], Frame], image_size: Sequence[int] | None,
             frame_stride: int = 1, sharpest_of: int = 0) -> SceneData:
    """Read the frames of `fl` (every frame_stride-th) at the training size into one SceneData.

    read_frame(i) reads frame fl.names[i]; depth and label maps of another size than the colour
    are resized with nearest neighbour after a same-aspect check.  sharpest_of=n > 1 keeps
    the sharpest frame of every n (`sharpest_in_windows`) instead of a stride; test frames
    are always kept (they are what is scored).
    """
    keep = [i for i, _ in enumerate(fl.names)][:: max(int(frame_stride or 1), 1)]
    if sharpest_of and int(sharpest_of) > 1:
        if fl.color_paths is None:
            raise ValueError("data.sharpest_of is not available for this layout")
        test = {n for n in fl.test}
        picked = set(sharpest_in_windows(fl.color_paths, int(sharpest_of)))
        keep = [i for i, n in enumerate(fl.names) if i in picked or n in test]
        fl.notes.append(f"data.sharpest_of={sharpest_of}: kept {len(keep)} of {len(fl.names)} frames "
                        "(sharpest per window, Panoptic Lifting's blur score; test frames kept)")
    size = target_size(fl, image_size)
    buf = FrameBuffer(len(keep), size, depth=fl.has_depth)
    K_out, lower_res = [], set()
    for slot, i in enumerate(keep):
        name = fl.names[i]
        frame = read_frame(i)
        cw, ch = fl.color_sizes[i]
        if (frame.rgb.shape[1], frame.rgb.shape[0]) != (cw, ch):
            raise SceneFormatError(f"{fl.root}: colour image of frame {name} is {frame.rgb.shape[1]}x"
                                   f"{frame.rgb.shape[0]} but its camera says {cw}x{ch}")
        maps = {"pseudo semantic map": frame.pseudo_semantic, "pseudo instance map": frame.pseudo_instance}
        if frame.depth is not None:
            maps["depth image"] = frame.depth
        for what, m in maps.items():
            checks.check_map_size(m, (cw, ch), f"{fl.root} ({what})", name, what, allow_lower=True)
            if m.shape[:2] != (ch, cw):
                lower_res.add(f"{what} {m.shape[1]}x{m.shape[0]}")
        checks.check_class_ids(frame.pseudo_semantic, fl.classes, f"{fl.root} (pseudo semantic map)", name)
        inst = frame.pseudo_instance
        if inst.size and inst.max() > np.iinfo(np.uint16).max:
            inst = per_frame_compact_ids(inst)
        buf.put(slot, resize_color(frame.rgb, size),
                resize_nearest(frame.depth.astype(np.float32), size) if frame.depth is not None else None,
                resize_nearest(frame.pseudo_semantic, size), resize_nearest(inst, size))
        K_out.append(scale_intrinsics(fl.K[i], (cw, ch), size))
    for what in sorted(lower_res):
        fl.notes.append(f"{what} resized to the colour's {size[0]}x{size[1]} with nearest neighbour "
                        "(same aspect ratio checked)")
    names = [fl.names[i] for i in keep]
    index = {n: k for k, n in enumerate(names)}
    stacks = buf.stacks()
    scene = SceneData(
        root=fl.root, frame_names=names, images=stacks["images"], depths=stacks["depths"],
        c2w=torch.from_numpy(np.stack([fl.c2w[i] for i in keep])).float(),
        K=torch.from_numpy(np.stack(K_out)).float(),
        pseudo_semantic=stacks["pseudo_semantic"], pseudo_instance=stacks["pseudo_instance"],
        classes=fl.classes,
        train_ids=[index[n] for n in fl.train if n in index],
        test_ids=[index[n] for n in fl.test if n in index])
    scene.has_depth = fl.has_depth
    scene.points = None if fl.points is None else torch.from_numpy(np.asarray(fl.points, np.float32))
    scene.point_colors = (None if fl.point_colors is None
                          else torch.from_numpy(np.asarray(fl.point_colors, np.float32)))
    for note in fl.notes:  # say what was converted: the log of a real scan must explain itself
        log.info("data: %s", note)
    if not scene.train_ids or not scene.test_ids:
        raise SceneFormatError(f"{fl.root}: after data.frame_stride={frame_stride} the scene has "
                               f"{len(scene.train_ids)} train / {len(scene.test_ids)} test frames; "
                               "both must be non-empty (lower the stride)")
    return scene


# ----------------------------------------------------------------------------- ground truth

def load_gt_maps(paths: list[tuple[Path, Path]], names: list[str], size: tuple[int, int],
                 classes: ClassTable) -> tuple[torch.Tensor, torch.Tensor]:
    """[(semantic path, instance path)] per frame -> (sem, inst) [F, H, W] int64 at size (W, H)."""
    sems, insts = [], []
    for (sp, ip), name in zip(paths, names):
        sem = read_id_map(sp, name, "ground-truth semantic map")
        checks.check_class_ids(sem, classes, sp, name)
        sems.append(resize_nearest(sem, size))
        insts.append(resize_nearest(read_id_map(ip, name, "ground-truth instance map"), size))
    return torch.from_numpy(np.stack(sems)), torch.from_numpy(np.stack(insts))
