"""Click to select: the Gaussian that contributes most to a pixel, and its object.

Rasterizer-neutral, through the public project()/render() interface only: project with the
view's own camera (so footprints are exactly the ones drawn), take as candidates the projected
Gaussians whose footprint box (`Projection.radii`, conservative in every backend) holds the
pixel centre, and render one one-hot channel per candidate: channel k at the pixel is then
candidate k's blend weight w = alpha T there, by the backend's own compositing (torch, gsplat,
2DGS alike); the argmax is the top contributor.  A cropped 1x1 camera would be cheaper but is
not exact: the EWA Jacobian clamps centres to the camera's field of view, which a crop changes.
"""

from __future__ import annotations

import torch
from torch import Tensor

from psplat.core.cameras import Camera

_BLOCK = 256  # candidates per render: bounds the [M, block] channels; a count gsplat supports


@torch.no_grad()
def pixel_weights(module, camera: Camera, u: int, v: int) -> tuple[Tensor, Tensor]:
    """-> (ids [K] of the Gaussians whose footprint may cover pixel (u, v), their blend weights [K])."""
    geom = module.base.activate(module.params)
    cam = camera.to(geom.means.device)
    proj = module.rasterizer.project(geom.means, geom.quats, geom.scales, geom.opacities, cam)
    centre = torch.tensor([u + 0.5, v + 0.5], device=geom.means.device, dtype=proj.means2d.dtype)
    reach = proj.radii.to(proj.means2d.dtype) + 0.5
    cand = torch.nonzero(((proj.means2d.detach() - centre).abs() <= reach).all(-1)).squeeze(1)
    weights = []
    for block in cand.split(_BLOCK):
        onehot = torch.zeros(proj.num_visible, len(block), device=cand.device, dtype=geom.means.dtype)
        onehot[block, torch.arange(len(block), device=cand.device)] = 1.0
        weights.append(module.rasterizer.render(proj, onehot).channels[int(v), int(u)])
    w = torch.cat(weights) if weights else geom.means.new_zeros(0)
    return proj.ids[cand], w


def top_gaussian(module, camera: Camera, u: int, v: int) -> int | None:
    """Index (into all Gaussians) of the top contributor to pixel (u, v); None over empty space."""
    ids, w = pixel_weights(module, camera, u, v)
    if w.numel() == 0 or float(w.max()) <= 0:
        return None
    return int(ids[w.argmax()])


def pick_object(module, instance: Tensor, camera: Camera, u: int, v: int) -> int:
    """Object id under pixel (u, v): the object (0 = stuff / none) whose Gaussians carry the most
    blend weight there; `instance` [N] is each Gaussian's object id.

    Summed per object rather than the single top Gaussian: the render's labels are blends, and
    at an object's rim the top Gaussian is often a background one while the object's several
    Gaussians together outweigh it (the single-Gaussian rule missed 5 % of clicks inside
    rendered objects on the viewer tests' run).
    """
    ids, w = pixel_weights(module, camera, u, v)
    if w.numel() == 0 or float(w.max()) <= 0:
        return 0
    obj = instance.to(ids.device)[ids].long()
    keys, inverse = torch.unique(obj, return_inverse=True)
    totals = torch.zeros(keys.shape[0], dtype=w.dtype, device=w.device).index_add_(0, inverse, w)
    return int(keys[totals.argmax()])
