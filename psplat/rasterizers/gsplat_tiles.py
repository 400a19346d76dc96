"""gsplat's tile binning, shared by both gsplat backends (gsplat_backend: 3DGS,
gsplat_2dgs_backend: 2DGS).  Imported lazily with them: needs gsplat and a CUDA device."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from psplat.rasterizers.types import Projection


def tiles(proj: Projection, tile_size: int, means2d: Tensor, image_ids: Tensor,
          cache_key: str) -> tuple[Tensor, Tensor]:
    """(isect_offsets [1, th, tw], flatten_ids [n_isects]) of proj's M primitives at
    means2d [M, 2] (the centres gsplat's kernels use) with proj.radii / proj.depths, one
    image (image_ids [M] int32, all 0); cached in proj.cache under (cache_key, tile_size)."""
    key = (cache_key, tile_size)
    if key not in proj.cache:
        proj.cache[key] = _bin(proj, tile_size, means2d, image_ids)
    return proj.cache[key]


@torch.no_grad()
def _bin(proj: Projection, tile_size: int, means2d: Tensor,
         image_ids: Tensor) -> tuple[Tensor, Tensor]:
    from gsplat.cuda._wrapper import isect_offset_encode, isect_tiles

    cam = proj.camera
    tw = math.ceil(cam.width / tile_size)
    th = math.ceil(cam.height / tile_size)
    _, isect_ids, flatten_ids = isect_tiles(
        means2d.detach(), proj.radii, proj.depths.detach(), tile_size, tw, th, packed=True,
        n_images=1, image_ids=image_ids, gaussian_ids=proj.ids.int())
    offsets = isect_offset_encode(isect_ids, 1, tw, th).reshape(1, th, tw)
    return offsets, flatten_ids
