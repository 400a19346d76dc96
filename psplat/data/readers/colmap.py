"""`data=colmap`: a COLMAP sparse model (read with pycolmap, never parsed by hand) + images.

Layout (data.root):
    images/<name>                       the undistorted images the model refers to
    sparse/0/ or sparse/                cameras, images, points3D (.bin or .txt), PINHOLE or
                                        SIMPLE_PINHOLE cameras (run `colmap image_undistorter`
                                        first for distorted models)
    pseudo_semantic/ pseudo_instance/ [depth/] [gt_*/] classes.json [splits.json]   by image stem

Conventions (checked against COLMAP's docs and the gsplat #151 discussion): COLMAP stores
world-to-camera (cam_from_world) with OpenCV camera axes, so c2w = inverse, no axis flip; its
pixel coordinates put the centre of the top-left pixel at (0.5, 0.5), the same as psplat, so K is
used as is.  The model's 3D points (same world frame) start the Gaussians when there is no depth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from psplat.data.readers.common import FrameList, assemble, check_frame_list
from psplat.data.readers.stem_layout import (
    StemFrames,
    attach_stem_ground_truth,
    has_depth_folder,
    load_classes,
    read_splits_by_stem,
    stems_of,
)
from psplat.data.scene_reader import SceneData, SceneFormatError

PINHOLE_MODELS = ("PINHOLE", "SIMPLE_PINHOLE")


def _pycolmap():
    try:
        import pycolmap
    except ImportError as e:
        raise ImportError("data=colmap / data=scannetpp need pycolmap: pip install 'psplat[colmap]'") from e
    return pycolmap


def find_model(root: Path) -> Path:
    for sub in ("sparse/0", "sparse", "colmap", "."):
        folder = root / sub
        if any((folder / f"cameras{ext}").is_file() for ext in (".bin", ".txt")):
            return folder
    raise FileNotFoundError(f"{root}: no COLMAP model found (looked for cameras.bin|txt in sparse/0/, "
                            "sparse/, colmap/ and the folder itself)")


def read_model(model_dir: Path, allow_distortion: bool = False) -> dict:
    """-> {images: {name: (c2w [4, 4], K [3, 3], (W, H))} of the posed images, points [P, 3],
    colors [P, 3] in [0, 1] (None without points), notes}.

    allow_distortion: use the pinhole part of a distorted camera (ScanNet++ iPhone) and say so.
    """
    pycolmap = _pycolmap()
    if not model_dir.is_dir():
        raise FileNotFoundError(f"{model_dir}: COLMAP model folder not found")
    rec = pycolmap.Reconstruction(str(model_dir))
    cams, notes = {}, []
    for cam_id, cam in rec.cameras.items():
        model = cam.model.name
        n_pinhole = 3 if model.startswith("SIMPLE") or model.startswith("RADIAL") else 4  # f, cx, cy (+ fy)
        extra = [abs(float(v)) for v in list(cam.params)[n_pinhole:]] if model not in PINHOLE_MODELS else []
        if model not in PINHOLE_MODELS and allow_distortion:
            if any(v > 0 for v in extra):
                notes.append(f"camera {cam_id} is {model}: its distortion {[round(v, 5) for v in extra]} "
                             "is ignored (pinhole part used)")
        elif model not in PINHOLE_MODELS:
            raise SceneFormatError(f"{model_dir}: camera {cam_id} is {model}; psplat renders pinhole "
                                   f"cameras ({', '.join(PINHOLE_MODELS)}). Undistort first: colmap "
                                   "image_undistorter --input_path <sparse> --output_path <out>")
        cams[cam_id] = (np.asarray(cam.calibration_matrix(), np.float64), (int(cam.width), int(cam.height)))
    images = {}
    for image in rec.images.values():
        if not image.has_pose:
            continue
        w2c = np.eye(4)
        w2c[:3, :4] = np.asarray(image.cam_from_world().matrix(), np.float64)
        K, size = cams[image.camera_id]
        images[image.name] = (np.linalg.inv(w2c), K, size)
    if rec.points3D:
        pts = np.stack([np.asarray(p.xyz, np.float64) for p in rec.points3D.values()])
        cols = np.stack([np.asarray(p.color, np.float64) for p in rec.points3D.values()]) / 255.0
    else:
        pts, cols = None, None
    return {"images": images, "points": pts, "colors": cols, "notes": notes}


def frame_list_of_model(model: dict, names: list[str], *, root: Path, stems: list[str],
                        classes_root: Path, train, test, has_depth: bool, note: str) -> FrameList:
    """The FrameList of the images `names` of a model read by `read_model` (poses, K, sizes,
    sparse points), with the class table of `classes_root`; `note` opens the log notes."""
    return FrameList(root=root, names=stems,
                     c2w=np.stack([model["images"][n][0] for n in names]),
                     K=np.stack([model["images"][n][1] for n in names]),
                     color_sizes=[model["images"][n][2] for n in names],
                     classes=load_classes(classes_root), train=train, test=test, has_depth=has_depth,
                     points=model["points"], point_colors=model["colors"],
                     notes=[note] + model["notes"])


def read(cfg) -> SceneData:
    root = Path(cfg.root)
    model_dir = find_model(root)
    model = read_model(model_dir)
    image_dir = root / cfg.get("images_dir", "images")
    names = sorted(model["images"])
    if not names:
        raise SceneFormatError(f"{model_dir}: the model has no posed image")
    paths = [image_dir / n for n in names]
    stems = stems_of(paths)
    depth = has_depth_folder(root, stems, cfg.get("use_depth"))
    train, test = read_splits_by_stem(root, stems)
    fl = frame_list_of_model(model, names, root=root, stems=stems, classes_root=root, train=train,
                             test=test, has_depth=depth,
                             note=f"COLMAP model {model_dir}: cam_from_world inverted to c2w (OpenCV "
                                  "axes); K as is (COLMAP pixel centres at +0.5, as psplat)")
    fl.color_paths = list(paths)
    check_frame_list(fl, str(model_dir))
    scene = assemble(fl, StemFrames(paths, root, depth), cfg.get("image_size"), cfg.get("frame_stride", 1),
                     cfg.get("sharpest_of", 0))
    attach_stem_ground_truth(scene, fl, root, cfg.get("image_size"))
    return scene
