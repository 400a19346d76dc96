"""`data=scannetpp data.sensor=iphone|dslr`: one ScanNet++ scene (data.root = data/<scene_id>).

File names follow the ScanNet++ toolkit (scannetpp/scannetpp, common/scene_release.py):

iphone (RGB + LiDAR depth + poses):
    iphone/rgb/frame_XXXXXX.jpg        colour (extracted from rgb.mkv by prepare_iphone_data.py)
    iphone/depth/frame_XXXXXX.png      uint16 mm, 256x192: lower resolution than the colour;
                                       resized to the training size with nearest neighbour after a
                                       same-aspect-ratio check (said in the log)
    iphone/colmap/                     COLMAP model of the frames (cameras, images, points3D)
dslr (no depth unless rendered from the mesh):
    dslr/resized_undistorted_images/   undistorted colour (dslr/undistort.py)
    dslr/nerfstudio/transforms_undistorted.json   pinhole cameras, OpenGL axes, frames/test_frames
    dslr/colmap/                       COLMAP model whose 3D points start the Gaussians
Masks (yours, by image stem): <sensor>/pseudo_semantic/, pseudo_instance/, classes.json,
[gt_semantic/, gt_instance/, splits.json]; depth for the DSLR if you rendered it:
dslr/depth/<stem>.png (uint16 mm).

Conventions: the iPhone COLMAP model is read like data=colmap (cam_from_world inverted, K as is,
pixel centres at +0.5); its OPENCV distortion is small and ignored (the pinhole part is used, as
the toolkit's camera_to_intrinsic does).  The DSLR transforms were written by the toolkit's
common/utils/nerfstudio.py, which flips the camera axes to OpenGL *and* permutes the world
(rows [1, 0, 2] of c2w, then row 2 negated): the COLMAP points get the same world permutation
(WORLD_FROM_COLMAP) so they line up with the cameras.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from psplat.data.readers import colmap as colmap_reader
from psplat.data.readers import nerfstudio as nerfstudio_reader
from psplat.data.readers.common import assemble, check_frame_list
from psplat.data.readers.stem_layout import StemFrames, attach_stem_ground_truth, read_splits_by_stem, stems_of
from psplat.data.scene_reader import SceneData, SceneFormatError

SENSORS = ("iphone", "dslr")
# common/utils/nerfstudio.py convert_frames: c2w = c2w[[1, 0, 2, 3]]; c2w[2] *= -1.
WORLD_FROM_COLMAP = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _masks_dir(root: Path, sensor: str) -> Path:
    masks = root / sensor
    if not (masks / "classes.json").is_file() and (root / "classes.json").is_file():
        return root
    return masks


def _read_iphone(cfg, root: Path) -> SceneData:
    sensor_dir = root / "iphone"
    model = colmap_reader.read_model(sensor_dir / "colmap", allow_distortion=True)
    names = sorted(model["images"])
    if not names:
        raise SceneFormatError(f"{sensor_dir / 'colmap'}: the model has no posed image")
    paths = [sensor_dir / "rgb" / n for n in names]
    stems = stems_of(paths)
    masks = _masks_dir(root, "iphone")
    depth = cfg.get("use_depth") is not False
    if depth:
        missing = [s for s in stems if not (sensor_dir / "depth" / f"{s}.png").is_file()]
        if missing:
            raise FileNotFoundError(f"{sensor_dir / 'depth'}: no depth for frame(s) {missing[:5]} "
                                    "(run the toolkit's prepare_iphone_data.py with extract_depth, "
                                    "or set data.use_depth=false)")
    train, test = read_splits_by_stem(masks, stems)
    fl = colmap_reader.frame_list_of_model(
        model, names, root=root, stems=stems, classes_root=masks, train=train, test=test,
        has_depth=depth, note=f"ScanNet++ iPhone: COLMAP model {sensor_dir / 'colmap'} (c2w OpenCV, K as is)")
    fl.color_paths = list(paths)
    check_frame_list(fl, str(sensor_dir / "colmap"))
    scene = assemble(fl, StemFrames(paths, masks, depth, sensor_dir / "depth"), cfg.get("image_size"),
                     cfg.get("frame_stride", 1),
                     cfg.get("sharpest_of", 0))
    attach_stem_ground_truth(scene, fl, masks, cfg.get("image_size"))
    return scene


def _read_dslr(cfg, root: Path) -> SceneData:
    dslr = root / "dslr"
    transforms = dslr / "nerfstudio" / cfg.get("transforms", "transforms_undistorted.json")
    if not transforms.is_file():
        raise FileNotFoundError(f"{transforms}: not found (the ScanNet++ toolkit's dslr/undistort.py "
                                "writes it beside transforms.json)")
    points, notes = None, []
    if any((dslr / "colmap" / f"points3D{e}").is_file() for e in (".bin", ".txt")):
        model = colmap_reader.read_model(dslr / "colmap", allow_distortion=True)
        if model["points"] is not None:
            points = (model["points"] @ WORLD_FROM_COLMAP.T, model["colors"])
            notes.append(f"{len(points[0])} COLMAP points of {dslr / 'colmap'} moved into the "
                         "transforms' world (the toolkit's axis permutation)")
    return nerfstudio_reader.read(cfg, transforms=transforms, image_dir=dslr / "resized_undistorted_images",
                                  masks=_masks_dir(root, "dslr"), extra_notes=notes, points=points)


def read(cfg) -> SceneData:
    root = Path(cfg.root)
    sensor = cfg.get("sensor", "iphone")
    if sensor not in SENSORS:
        raise ValueError(f"data.sensor must be one of {SENSORS}, got '{sensor}'")
    if not (root / sensor).is_dir():
        raise FileNotFoundError(f"{root / sensor}: no {sensor}/ folder in the ScanNet++ scene "
                                "(data.root must be data/<scene_id>)")
    return _read_iphone(cfg, root) if sensor == "iphone" else _read_dslr(cfg, root)
