"""Rasterizer backends behind one interface (see types.py).

``torch``: pure-torch reference, any device.  ``gsplat``: gsplat CUDA kernels, imported lazily
so that importing psplat never needs CUDA.
"""

from __future__ import annotations

from typing import Any

import torch

from psplat.rasterizers.torch_ewa import TorchRasterizer
from psplat.rasterizers.types import Projection, Rasterizer, RenderOutput

__all__ = ["Projection", "RenderOutput", "Rasterizer", "TorchRasterizer", "GsplatRasterizer",
           "make_rasterizer"]


def __getattr__(name: str):
    # GsplatRasterizer on first access only, so `import psplat.rasterizers` never loads gsplat
    if name == "GsplatRasterizer":
        from psplat.rasterizers.gsplat_backend import GsplatRasterizer

        return GsplatRasterizer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_rasterizer(name: str, **kwargs: Any) -> Rasterizer:
    """name "torch" -> TorchRasterizer(**kwargs); "gsplat" -> GsplatRasterizer(**kwargs)."""
    if name == "torch":
        return TorchRasterizer(**kwargs)
    if name == "gsplat":
        if not torch.cuda.is_available():
            raise RuntimeError("rasterizer 'gsplat' needs a CUDA device, and none is available; "
                               "use rasterizer=torch on this machine")
        from psplat.rasterizers.gsplat_backend import GsplatRasterizer

        return GsplatRasterizer(**kwargs)
    raise ValueError(f"unknown rasterizer {name!r}; expected 'torch' or 'gsplat'")
