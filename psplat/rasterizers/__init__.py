"""Rasterizers behind one interface (see types.py), chosen by config, not by name here.

conf/rasterizer/<name>.yaml holds one Hydra `_target_` node per primitive the backend draws
(`for_3dgs`, `for_2dgs`); `psplat.train.job.build_rasterizer(cfg, primitive)` builds the one a base
needs.  ``torch``: pure-torch reference, any device.  ``gsplat``: gsplat CUDA kernels, imported
lazily so that importing psplat never needs CUDA (the class refuses to build without it).
"""

from __future__ import annotations

from psplat.rasterizers.gsplat_backend import GsplatRasterizer
from psplat.rasterizers.torch_3dgs import TorchRasterizer
from psplat.rasterizers.types import EWAProjection, Projection, Rasterizer, RenderOutput

__all__ = ["Projection", "EWAProjection", "RenderOutput", "Rasterizer", "TorchRasterizer",
           "GsplatRasterizer"]


def __getattr__(name: str):
    # GsplatRasterizer on first access only, so `import psplat.rasterizers` never loads gsplat
    if name == "GsplatRasterizer":
        return GsplatRasterizer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
