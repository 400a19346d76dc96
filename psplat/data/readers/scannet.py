"""`data=scannet` (and the embedded synthetic scene): the ScanNet export layout, read by
`psplat.data.scene_reader.load_scene` (its checks live there), plus the pixel-centre convention.

ScanNet's SensReader writes intrinsic_color.txt from its calibration, which (like OpenCV) puts
pixel centres at integer coordinates; psplat renders pixel centres at +0.5, so with
`data.pixel_centre=integer` (conf/data/scannet.yaml) cx, cy get + 0.5 before scaling to the
training size.  The synthetic generator and `psplat.data.convert` say which convention they
wrote: the generator writes psplat's own (`half`, conf/data/synthetic.yaml), the converter
writes ScanNet's (`integer`).
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch

from psplat.data.readers.common import integer_to_half
from psplat.data.scene_reader import SceneData, list_frames, load_scene, read_color, read_intrinsics, scale_intrinsics

log = logging.getLogger("psplat")
PIXEL_CENTRES = ("integer", "half")


def read_root(root: Path, cfg) -> SceneData:
    image_size = tuple(cfg.image_size) if cfg.get("image_size") else None
    centre = cfg.get("pixel_centre", "integer")
    if centre not in PIXEL_CENTRES:
        raise ValueError(f"data.pixel_centre must be one of {PIXEL_CENTRES}, got '{centre}'")
    scene = load_scene(root, image_size=image_size, lower_res_maps=bool(cfg.get("lower_res_maps", True)),
                       frame_stride=int(cfg.get("frame_stride", 1) or 1))
    if centre == "integer":
        rgb = read_color(root, list_frames(root)[0])
        color_size = (int(rgb.shape[1]), int(rgb.shape[0]))
        K = scale_intrinsics(integer_to_half(read_intrinsics(root, "color")), color_size,
                             (scene.width, scene.height))
        scene.K = torch.from_numpy(K).float().expand(scene.num_frames, 3, 3).clone()
        log.info("data: %s/intrinsic/intrinsic_color.txt has pixel centres at integers "
                 "(ScanNet/OpenCV): cx, cy + 0.5 for psplat's +0.5 centres", root)
    return scene


def read(cfg) -> SceneData:
    return read_root(Path(cfg.root), cfg)
