"""Click to select: the Gaussian that contributes most to a pixel, and its object.

Rasterizer-neutral, through the public project()/render() interface only: a 1x1 camera centred
on the pixel sees just the Gaussians that cover it, and rendering the identity matrix as their
channels returns each one's blend weight w_i = alpha_i T_i at that pixel; the argmax is the top
contributor.  This is exact for any backend (torch, gsplat, 2DGS) because it is the backend's
own compositing, and costs one tiny render.
"""

from __future__ import annotations

import torch
from torch import Tensor

from psplat.cameras import Camera

_BLOCK = 4096  # channels per render: bounds the identity matrix for a pixel under many Gaussians


def pixel_camera(camera: Camera, u: int, v: int) -> Camera:
    """The 1x1 camera whose only pixel is pixel (u, v) of `camera` (same pose and focal length)."""
    K = camera.K.clone()
    K[0, 2] -= u
    K[1, 2] -= v
    return Camera(camera.viewmat, K, 1, 1, camera.near, camera.far)


@torch.no_grad()
def pixel_weights(module, camera: Camera, u: int, v: int) -> tuple[Tensor, Tensor]:
    """-> (ids [M] of the Gaussians covering pixel (u, v), their blend weights [M] there)."""
    geom = module.base.activate(module.params)
    cam = pixel_camera(camera, int(u), int(v)).to(geom.means.device)
    proj = module.rasterizer.project(geom.means, geom.quats, geom.scales, geom.opacities, cam)
    m = proj.num_visible
    if m == 0:
        return proj.ids, geom.means.new_zeros(0)
    eye = torch.eye(m, device=geom.means.device, dtype=geom.means.dtype)
    weights = torch.cat([module.rasterizer.render(proj, eye[:, s:s + _BLOCK]).channels[0, 0]
                         for s in range(0, m, _BLOCK)])
    return proj.ids, weights


def top_gaussian(module, camera: Camera, u: int, v: int) -> int | None:
    """Index (into all Gaussians) of the top contributor to pixel (u, v); None over empty space."""
    ids, w = pixel_weights(module, camera, u, v)
    if w.numel() == 0 or float(w.max()) <= 0:
        return None
    return int(ids[w.argmax()])


def pick_object(module, instance: Tensor, camera: Camera, u: int, v: int) -> int:
    """Object id under pixel (u, v): `instance` [N] is each Gaussian's object id (0 = none)."""
    g = top_gaussian(module, camera, u, v)
    return 0 if g is None else int(instance[g])
