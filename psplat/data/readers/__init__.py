"""One reader per data layout (`data=<layout>`), all producing `psplat.data.SceneData`.

A layout's yaml (conf/data/<layout>.yaml) names its reader in `data.reader._target_`, a
function `read(cfg) -> SceneData` that is handed the whole `data` node; nothing here lists
the readers, so a new layout is one module plus one yaml (docs/extending.md).  Today's:

    scannet            ScanNet export layout (readers/scannet.py -> scene_reader.load_scene)
    synthetic          the embedded room, generated into the ScanNet layout, then read as above
    panoptic_lifting   Panoptic Lifting's preprocessed scenes (readers/panoptic_lifting.py)
    scannetpp          ScanNet++ iPhone or DSLR, data.sensor=iphone|dslr (readers/scannetpp.py)
    colmap             a COLMAP sparse model + images (readers/colmap.py, via pycolmap)
    nerfstudio         a nerfstudio / Instant-NGP transforms.json + images (readers/nerfstudio.py)

Each module's docstring states its files and every convention it converts; docs/data.md cites
where each was checked.  `read_scene(data_cfg)` -> scene is what psplat.train.job calls.
"""

from __future__ import annotations

import logging

from omegaconf import OmegaConf

from psplat.core.registry import resolve
from psplat.data import checks

log = logging.getLogger("psplat")


def read_scene(data_cfg):
    """data config -> SceneData, through the reader `data.reader._target_` names.

    A configured `data.root` is checked first (an existing, non-empty folder), so every reader
    starts from a folder that exists; the synthetic layout has none (its reader generates one).
    """
    layout = data_cfg.get("name", "?")
    reader = data_cfg.get("reader")
    if reader is None:
        raise ValueError(f"data={layout}: no data.reader; a layout's yaml (conf/data/<layout>.yaml) names its "
                         "reader as `reader: {_target_: pkg.module.read}` (docs/extending.md)")
    if OmegaConf.is_config(data_cfg) and OmegaConf.is_missing(data_cfg, "root"):
        raise ValueError(f"data={layout} needs data.root=/path/to/scene (see docs/data.md for its layout)")
    if data_cfg.get("root") is not None:
        checks.check_scene_root(data_cfg.root)
    # The reader's own errors name the file and frame: they pass through unchanged.
    return resolve(reader, "data.reader")(data_cfg)


def log_depth_state(scene) -> None:
    """Say what a depth-free scene switches off (called once the scene is read)."""
    if getattr(scene, "has_depth", True):
        return
    pts = 0 if scene.points is None else int(scene.points.shape[0])
    log.warning("data: no depth in this scene: depth losses are off (no valid pixel), the warp loss "
                "uses rendered depth, initial Gaussians come from %s",
                f"{pts} sparse points" if pts else "random points in the cameras' bounding box")
