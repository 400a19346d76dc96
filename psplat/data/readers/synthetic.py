"""`data=synthetic`: the embedded procedural room, generated (once, cached) into the ScanNet
export layout from `data.synthetic` and read back by the ScanNet reader.

The generated folder is `data.cache_dir/<hash of data.synthetic>/`; it becomes the scene's
root (ground truth for the evaluation is read from there).  The generator writes K with
psplat's own pixel centres (+0.5), which conf/data/synthetic.yaml states as `pixel_centre: half`.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from psplat.data.readers.scannet import read_root
from psplat.data.scene_reader import SceneData
from psplat.data.synthetic import ensure_synthetic_scene


def read(cfg) -> SceneData:
    """data config (conf/data/synthetic.yaml) -> the scene, generated into the cache first."""
    options = cfg.synthetic
    options = OmegaConf.to_container(options) if OmegaConf.is_config(options) else dict(options)
    root = ensure_synthetic_scene(cfg.cache_dir, **options)
    return read_root(Path(root), cfg)
