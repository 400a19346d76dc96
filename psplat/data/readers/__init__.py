"""One reader per data layout (`data=<kind>`), all producing `psplat.data.SceneData`.

    scannet            ScanNet export layout (readers/scannet.py -> scene_reader.load_scene)
    synthetic          the embedded room, generated into the ScanNet layout, then read as above
    panoptic_lifting   Panoptic Lifting's preprocessed scenes (readers/panoptic_lifting.py)
    scannetpp          ScanNet++ iPhone or DSLR, data.sensor=iphone|dslr (readers/scannetpp.py)
    colmap             a COLMAP sparse model + images (readers/colmap.py, via pycolmap)
    nerfstudio         a nerfstudio / Instant-NGP transforms.json + images (readers/nerfstudio.py)

Each module's docstring states its files and every convention it converts; docs/data.md cites
where each was checked.  `read_scene(data_cfg)` -> (root, scene) is what psplat.run calls.
"""

from __future__ import annotations

import importlib
import logging
from pathlib import Path

log = logging.getLogger("psplat")

READERS = {
    "scannet": "psplat.data.readers.scannet",
    "panoptic_lifting": "psplat.data.readers.panoptic_lifting",
    "scannetpp": "psplat.data.readers.scannetpp",
    "colmap": "psplat.data.readers.colmap",
    "nerfstudio": "psplat.data.readers.nerfstudio",
}


def read_scene(data_cfg):
    """data config -> (root, SceneData); the synthetic scene is generated (cached) first."""
    kind = data_cfg.get("kind")
    if kind == "synthetic":
        from omegaconf import OmegaConf

        from psplat.data.readers.scannet import read_root
        from psplat.data.synthetic import ensure_synthetic_scene

        synthetic = data_cfg.synthetic
        synthetic = OmegaConf.to_container(synthetic) if OmegaConf.is_config(synthetic) else dict(synthetic)
        root = ensure_synthetic_scene(data_cfg.cache_dir, **synthetic)
        return Path(root), read_root(Path(root), data_cfg)
    if kind not in READERS:
        raise ValueError(f"unknown data.kind '{kind}': one of synthetic, {', '.join(READERS)}")
    if not data_cfg.get("root"):
        raise ValueError(f"data={kind} needs data.root=/path/to/scene (see docs/data.md for its layout)")
    from psplat.data import checks

    root = checks.check_scene_root(data_cfg.root)
    scene = importlib.import_module(READERS[kind]).read(data_cfg)
    return root, scene


def log_depth_state(scene) -> None:
    """Say what a depth-free scene switches off (called once the scene is read)."""
    if getattr(scene, "has_depth", True):
        return
    pts = 0 if scene.points is None else int(scene.points.shape[0])
    log.warning("data: no depth in this scene: depth losses are off (no valid pixel), the warp loss "
                "uses rendered depth, initial Gaussians come from %s",
                f"{pts} sparse points" if pts else "random points in the cameras' bounding box")
