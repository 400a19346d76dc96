"""`data=nerfstudio`: a nerfstudio / Instant-NGP `transforms.json` + images.

Layout (data.root):
    transforms.json    {fl_x, fl_y, cx, cy, w, h, camera_model, frames: [{file_path,
                       transform_matrix, [fl_x ...], [depth_file_path]}], [test_frames],
                       [train_filenames / test_filenames]}
    the images at each frame's file_path (relative to data.root)
    pseudo_semantic/ pseudo_instance/ [depth/] [gt_*/] classes.json [splits.json]   by image stem

Conventions (nerfstudio's "Data conventions" page): transform_matrix is camera-to-world with
OpenGL/Blender camera axes (+x right, +y up, +z back, looking down -z); psplat uses OpenCV axes,
so the camera's y and z columns are negated (`opengl_to_opencv`), the world frame is kept.
Pixel coordinates refer to pixel centres (+0.5), as in psplat: K is used as is.  Only the
pinhole part of the camera is used: a distorted camera_model (k1..k4, p1, p2 non-zero) is an
error (undistort first; ScanNet++ ships transforms_undistorted.json for that).
Depth: a frame's depth_file_path (nerfstudio: uint16, x depth_unit_scale_factor, default
1e-3 m), else depth/<stem>.png (uint16 mm), else none.
Split: splits.json, else test_frames (ScanNet++) or test_filenames (nerfstudio), else every
5th frame.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from psplat.data.readers.common import FrameList, assemble, check_frame_list, opengl_to_opencv
from psplat.data.readers.stem_layout import (
    StemFrames,
    attach_stem_ground_truth,
    has_depth_folder,
    load_classes,
    read_splits_by_stem,
    stems_of,
)
from psplat.data.scene_reader import SceneData, SceneFormatError

DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")


def _intrinsics(meta: dict, frame: dict, path: Path) -> tuple[np.ndarray, tuple[int, int]]:
    get = lambda k: frame.get(k, meta.get(k))  # per-frame values override the shared ones
    missing = [k for k in ("fl_x", "fl_y", "cx", "cy", "w", "h") if get(k) is None]
    if missing:
        raise SceneFormatError(f"{path}: frame {frame.get('file_path')} has no {missing} (neither "
                               "per frame nor at the top of the file)")
    bent = [k for k in DISTORTION_KEYS if abs(float(get(k) or 0.0)) > 0]
    if bent:
        raise SceneFormatError(f"{path}: frame {frame.get('file_path')} has distortion {bent} "
                               f"(camera_model {get('camera_model')}); psplat renders pinhole cameras: "
                               "undistort the images first")
    K = np.array([[float(get("fl_x")), 0.0, float(get("cx"))],
                  [0.0, float(get("fl_y")), float(get("cy"))],
                  [0.0, 0.0, 1.0]])
    return K, (int(get("w")), int(get("h")))


def read_transforms(path: Path) -> dict:
    """-> {frames: [(file_path, c2w OpenCV [4, 4], K, (W, H), depth path|None)], test: [file_path]}."""
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SceneFormatError(f"{path}: unreadable transforms.json: {e}") from e
    frames, test = [], []
    for key in ("frames", "test_frames"):
        for f in meta.get(key, []):
            if "file_path" not in f or "transform_matrix" not in f:
                raise SceneFormatError(f"{path}: a frame of '{key}' lacks file_path or transform_matrix")
            c2w_gl = np.asarray(f["transform_matrix"], np.float64)
            if c2w_gl.shape != (4, 4):
                raise SceneFormatError(f"{path}: transform_matrix of {f['file_path']} must be 4x4, "
                                       f"got {c2w_gl.shape}")
            K, size = _intrinsics(meta, f, path)
            frames.append((f["file_path"], opengl_to_opencv(c2w_gl), K, size, f.get("depth_file_path")))
            if key == "test_frames":
                test.append(f["file_path"])
    if not frames:
        raise SceneFormatError(f"{path}: no frames")
    test += list(meta.get("test_filenames", []))
    return {"frames": frames, "test": test, "depth_scale": float(meta.get("depth_unit_scale_factor", 1e-3))}


def read(cfg, transforms: Path | None = None, image_dir: Path | None = None,
         masks: Path | None = None, extra_notes: list[str] | None = None,
         points: tuple[np.ndarray, np.ndarray] | None = None) -> SceneData:
    """Also the DSLR half of data=scannetpp (its own transforms, image folder and points)."""
    root = Path(cfg.root)
    transforms = transforms or root / cfg.get("transforms", "transforms.json")
    base = image_dir or transforms.parent
    masks = masks or root
    meta = read_transforms(transforms)
    frames = meta["frames"]
    paths = [base / f[0] for f in frames]
    stems = stems_of(paths)
    order = sorted(range(len(stems)), key=lambda i: stems[i])  # capture order = name order
    frames, paths, stems = [frames[i] for i in order], [paths[i] for i in order], [stems[i] for i in order]
    given_test = [Path(p).stem for p in meta["test"]]
    given = ([s for s in stems if s not in set(given_test)], given_test) if given_test else None
    train, test = read_splits_by_stem(masks, stems, given)

    depth_paths = [f[4] for f in frames]
    if cfg.get("use_depth") is not False and all(depth_paths):
        depth, depth_dir = True, None
        scale = 1.0 / meta["depth_scale"]
        if len({str(Path(p).parent) for p in depth_paths}) != 1:
            raise SceneFormatError(f"{transforms}: depth_file_path must share one folder")
        depth_dir = base / Path(depth_paths[0]).parent
    else:
        depth, depth_dir, scale = has_depth_folder(masks, stems, cfg.get("use_depth")), None, 1000.0
    notes = [f"{transforms}: OpenGL camera axes converted to OpenCV (y, z columns negated); K as is "
             "(nerfstudio pixel centres at +0.5, as psplat)"] + list(extra_notes or [])
    fl = FrameList(root=root, names=stems, c2w=np.stack([f[1] for f in frames]),
                   K=np.stack([f[2] for f in frames]), color_sizes=[f[3] for f in frames],
                   classes=load_classes(masks), train=train, test=test, has_depth=depth,
                   points=points[0] if points else None, point_colors=points[1] if points else None,
                   notes=notes)
    fl.color_paths = list(paths)
    check_frame_list(fl, str(transforms))
    scene = assemble(fl, StemFrames(paths, masks, depth, depth_dir, scale), cfg.get("image_size"),
                     cfg.get("frame_stride", 1),
                     cfg.get("sharpest_of", 0))
    attach_stem_ground_truth(scene, fl, masks, cfg.get("image_size"))
    return scene
