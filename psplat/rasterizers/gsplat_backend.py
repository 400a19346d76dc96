"""The Rasterizer interface on gsplat's CUDA kernels (packed mode).

Built from conf/rasterizer/gsplat.yaml (``rasterizer.for_3dgs``), imported lazily: importing this module needs gsplat, and
running it needs a CUDA device (gsplat compiles its kernels on first use).

Differences from the torch reference that gsplat 1.5.3 imposes (parity test allows for them):
* radii are ceil(3.33 sigma) per axis (ours: 3 sigma), so a few more border Gaussians are
  "visible" here;
* pixels are not limited to d2 <= 9; any pixel of an intersected tile with
  alpha >= 1/255 contributes.  Identical whenever opacity <= 0.35 (then alpha >= 1/255
  already implies d2 <= 9).
"""

from __future__ import annotations

import torch
from torch import Tensor

from psplat.core.cameras import Camera
from psplat.rasterizers.gsplat_tiles import tiles
from psplat.rasterizers.types import EWAProjection, RenderOutput

_CACHE_KEY = "gsplat"


class GsplatRasterizer:
    """3DGS through gsplat's fully_fused_projection / isect_tiles / rasterize_to_pixels.

    opacity_aware_radii passes opacities to the projection so gsplat shrinks radii (and
    culls Gaussians with opacity < 1/255), as gsplat's own ``rasterization()`` does; off by
    default to stay closest to the torch backend's 3-sigma visibility.
    """

    primitives = frozenset({"3dgs"})

    def __init__(self, tile_size: int = 16, eps2d: float = 0.3,
                 opacity_aware_radii: bool = False):
        if not torch.cuda.is_available():
            raise RuntimeError("GsplatRasterizer needs a CUDA device; use rasterizer=torch")
        self.tile_size = int(tile_size)
        self.eps2d = float(eps2d)
        self.opacity_aware_radii = bool(opacity_aware_radii)

    def project(self, means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor,
                camera: Camera) -> EWAProjection:
        from gsplat.cuda._wrapper import fully_fused_projection

        cam = camera.to(means.device)
        batch_ids, camera_ids, gaussian_ids, radii, means2d, depths, conics, _ = \
            fully_fused_projection(
                means, None, quats, scales, cam.viewmat[None].to(means), cam.K[None].to(means),
                cam.width, cam.height, eps2d=self.eps2d, near_plane=cam.near,
                far_plane=cam.far, packed=True,
                opacities=opacities if self.opacity_aware_radii else None)
        ids = gaussian_ids.long()
        proj = EWAProjection(ids=ids, means2d=means2d, conics=conics, depths=depths,
                             radii=radii, opacities=opacities[ids], camera=cam)
        # one image (batch 0, camera 0): gsplat's packed tile binning wants the image ids
        proj.cache[(_CACHE_KEY, "image_ids")] = (batch_ids + camera_ids).int()
        return proj

    def tiles(self, proj: EWAProjection) -> tuple[Tensor, Tensor]:
        """(isect_offsets [1, th, tw], flatten_ids [n_isects]), cached per Projection."""
        return tiles(proj, self.tile_size, proj.means2d,
                     proj.cache[(_CACHE_KEY, "image_ids")], _CACHE_KEY)

    def render(self, proj: EWAProjection, channels: Tensor,
               background: Tensor | None = None) -> RenderOutput:
        from gsplat.cuda._wrapper import rasterize_to_pixels

        cam = proj.camera
        n_ch = channels.shape[-1]
        offsets, flatten_ids = self.tiles(proj)
        # depth rides along as one more channel (gsplat "ED"); background is added here so
        # its gradient and the (1 - alpha) rule are the same as in the torch backend
        colors = torch.cat([channels, proj.depths[:, None].to(channels)], dim=-1)
        out, alpha = rasterize_to_pixels(
            proj.means2d, proj.conics, colors.contiguous(), proj.opacities, cam.width,
            cam.height, self.tile_size, offsets, flatten_ids, packed=True)
        out = out.reshape(cam.height, cam.width, n_ch + 1)
        alpha = alpha.reshape(cam.height, cam.width)
        color = out[..., :n_ch]
        if background is not None:
            color = color + (1.0 - alpha)[..., None] * background.to(color)
        return RenderOutput(channels=color, depth=out[..., n_ch] / alpha.clamp_min(1e-10),
                            alpha=alpha)
