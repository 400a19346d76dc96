"""Rasterizer backends behind one interface (see types.py).

``torch``: pure-torch reference, any device.  ``gsplat``: gsplat CUDA kernels, imported lazily
so that importing psplat never needs CUDA.
"""

from __future__ import annotations

from typing import Any

import torch

from psplat.rasterizers.torch_ewa import TorchRasterizer
from psplat.rasterizers.types import EWAProjection, Projection, Rasterizer, RenderOutput

__all__ = ["Projection", "EWAProjection", "RenderOutput", "Rasterizer", "TorchRasterizer",
           "GsplatRasterizer", "make_rasterizer"]


def __getattr__(name: str):
    # GsplatRasterizer on first access only, so `import psplat.rasterizers` never loads gsplat
    if name == "GsplatRasterizer":
        from psplat.rasterizers.gsplat_backend import GsplatRasterizer

        return GsplatRasterizer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# backend -> primitive -> "module:Class"; modules are imported only when asked for.
BACKENDS: dict[str, dict[str, str]] = {
    "torch": {"3dgs": "psplat.rasterizers.torch_ewa:TorchRasterizer",
              "2dgs": "psplat.rasterizers.torch_2dgs:Torch2DGSRasterizer"},
    "gsplat": {"3dgs": "psplat.rasterizers.gsplat_backend:GsplatRasterizer",
               "2dgs": "psplat.rasterizers.gsplat_2dgs_backend:Gsplat2DGSRasterizer"},
}


def supported_primitives(name: str) -> list[str]:
    if name not in BACKENDS:
        raise ValueError(f"unknown rasterizer {name!r}; expected one of {sorted(BACKENDS)}")
    return sorted(BACKENDS[name])


def make_rasterizer(name: str, primitive: str = "3dgs", **kwargs: Any) -> Rasterizer:
    """The `name` backend's rasterizer for `primitive` ("3dgs" ellipsoids, "2dgs" disks).

    A primitive the backend cannot draw, or gsplat without CUDA, is a clear error at start-up.
    """
    prims = supported_primitives(name)
    if primitive not in prims:
        raise ValueError(f"rasterizer={name} draws {prims} primitives, not '{primitive}'")
    if name == "gsplat" and not torch.cuda.is_available():
        raise RuntimeError("rasterizer 'gsplat' needs a CUDA device, and none is available; "
                           "use rasterizer=torch on this machine")
    import importlib

    module, cls = BACKENDS[name][primitive].split(":")
    return getattr(importlib.import_module(module), cls)(**kwargs)
