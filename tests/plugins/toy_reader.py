"""A toy reader (a data layout), written as a user would write a plugin: this module plus
tests/plugins/conf/data/toy.yaml, and no edit anywhere else in psplat.

The "layout" is the embedded synthetic room read through psplat's own reader, keeping every
`train_stride`-th training frame: a reader gets the whole `data` node and returns a SceneData.
"""

from __future__ import annotations

from psplat.data.readers.synthetic import read as read_synthetic
from psplat.data.scene_reader import SceneData


def read(cfg) -> SceneData:
    scene = read_synthetic(cfg)
    stride = int(cfg.train_stride)
    if stride < 1:
        raise ValueError(f"data.train_stride must be >= 1, got {stride}")
    scene.train_ids = scene.train_ids[::stride]
    return scene
