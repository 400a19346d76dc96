"""The Rasterizer interface on gsplat's 2DGS CUDA kernels (packed mode).

Imported lazily (needs gsplat; running needs a CUDA device: gsplat compiles its kernels on
first use).  Written from gsplat 1.5.3's ``rasterization_2dgs`` / ``_wrapper.py`` sources:
``fully_fused_projection_2dgs(packed=True)`` -> ``isect_tiles`` -> ``rasterize_to_pixels_2dgs``.

Differences from the torch reference (torch_2dgs.py) that gsplat 1.5.3 imposes:
* depth is the disk *centre* depth (rendered as the last colour channel, which gsplat's
  distortion also reads): matches ``Torch2DGSRasterizer(depth_mode="center")``, not the
  default per-pixel intersection depth;
* the low-pass centre c is gsplat's ``means2d``, the centre of the box of the projected 1-sigma
  ellipse, not the projected centre K p / p_z (they differ by a small perspective term);
* no per-pixel 3-sigma or near-plane test: any pixel of an intersected tile with
  alpha >= 1/255 contributes (identical whenever opacity <= 0.35: alpha >= 1/255 then implies
  min(s3, s2) <= 8.98), and rays parallel to the plane are skipped rather than low-passed;
* radii are ceil(3.33 x) the 1-sigma box half extents, so visible sets differ at the borders;

``Projection.means2d`` here is a fresh leaf holding gsplat's means2d whose ``.grad`` after
backward is the exact screen-space gradient of the disk centre at fixed depth (plus the
low-pass term): the same quantity as the torch backend's means2d.grad and as gsplat's own
``gradient_2dgs`` -- but exact, where gsplat's kernel writes that buffer from partially
accumulated sums.  It is tapped through the ray transform, whose third column is
z * (projected centre, 1): render adds z * (leaf - leaf.detach()) there (zero-valued), so the
leaf collects dL/dT[:2, 2] * z while the parameters get their gradient through gsplat's
projection backward only once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from psplat.core.cameras import Camera
from psplat.rasterizers.gsplat_tiles import tiles
from psplat.rasterizers.torch_2dgs import RenderOutput2D
from psplat.rasterizers.types import Projection, check_render_inputs

_CACHE_KEY = "gsplat_2dgs"


@dataclass
class GsplatProjection2D(Projection):
    """Projection plus gsplat's differentiable per-disk outputs (packed, [M, ...])."""

    kernel_means2d: Tensor = field(kw_only=True)  # [M, 2] gsplat means2d (in the graph)
    ray_transforms: Tensor = field(kw_only=True)  # [M, 3, 3] rows of K [s_u t_u, s_v t_v, p]
    normals_cam: Tensor = field(kw_only=True)  # [M, 3] camera-frame normals facing the camera
    image_ids: Tensor = field(kw_only=True)  # [M] int32, all 0 (one image)


class Gsplat2DGSRasterizer:
    """2DGS through gsplat's CUDA kernels; same interface and outputs as Torch2DGSRasterizer.

    tile_size: gsplat's tile edge (16 is the only tested value).  radius_clip: disks whose
    radii are both <= this are culled by gsplat's projection (0 keeps all).
    """

    primitives = frozenset({"2dgs"})

    def __init__(self, tile_size: int = 16, radius_clip: float = 0.0):
        if not torch.cuda.is_available():
            raise RuntimeError("Gsplat2DGSRasterizer needs a CUDA device; use the torch 2dgs "
                               "rasterizer (Torch2DGSRasterizer) on this machine")
        self.tile_size = int(tile_size)
        self.radius_clip = float(radius_clip)

    def project(self, means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor,
                camera: Camera) -> GsplatProjection2D:
        """means [N, 3], quats [N, 4] wxyz, scales [N, 3] (only [:, :2] used), opacities [N],
        all float32 CUDA -> GsplatProjection2D of the M visible disks."""
        from gsplat.cuda._wrapper import fully_fused_projection_2dgs

        cam = camera.to(means.device)
        (batch_ids, camera_ids, gaussian_ids, radii, means2d, depths, ray_transforms,
         normals) = fully_fused_projection_2dgs(
            means, quats, scales, cam.viewmat[None].to(means), cam.K[None].to(means),
            cam.width, cam.height, near_plane=cam.near, far_plane=cam.far,
            radius_clip=self.radius_clip, packed=True)
        ids = gaussian_ids.long()
        screen = means2d.detach().clone().requires_grad_(True)  # the gradient tap (docstring)
        return GsplatProjection2D(
            ids=ids, means2d=screen, depths=depths, radii=radii, opacities=opacities[ids],
            camera=cam, kernel_means2d=means2d, ray_transforms=ray_transforms, normals_cam=normals,
            image_ids=(batch_ids + camera_ids).int())

    def tiles(self, proj: GsplatProjection2D) -> tuple[Tensor, Tensor]:
        """(isect_offsets [1, th, tw], flatten_ids [n_isects]), cached per Projection."""
        return tiles(proj, self.tile_size, proj.kernel_means2d, proj.image_ids, _CACHE_KEY)

    def render(self, proj: GsplatProjection2D, channels: Tensor,
               background: Tensor | None = None) -> RenderOutput2D:
        """channels [M, C] aligned with proj.ids, background [C] or None -> RenderOutput2D
        (normals in the camera frame, depth / distortion on the centre depth)."""
        from gsplat.cuda._wrapper import rasterize_to_pixels_2dgs

        check_render_inputs(proj, channels, type(self).__name__, GsplatProjection2D)
        cam = proj.camera
        h, w = cam.height, cam.width
        n_ch = channels.shape[-1]
        offsets, flatten_ids = self.tiles(proj)
        # the means2d gradient tap: zero-valued, differentiable only w.r.t. the leaf
        tap = proj.means2d - proj.means2d.detach()  # [M, 2]
        z = proj.depths.detach()[:, None, None]
        unit = torch.zeros(2, 3, 3, dtype=tap.dtype, device=tap.device)
        unit[0, 0, 2] = 1.0  # T[0, 2] = z * projected centre x
        unit[1, 1, 2] = 1.0  # T[1, 2] = z * projected centre y
        ray_transforms = proj.ray_transforms + z * (tap[:, 0, None, None] * unit[0]
                                                    + tap[:, 1, None, None] * unit[1])
        # depth last: gsplat's distortion (and median depth) read the last colour channel
        colors = torch.cat([channels, proj.depths[:, None].to(channels)], dim=-1)
        render_colors, render_alphas, render_normals, render_distort, _ = \
            rasterize_to_pixels_2dgs(
                proj.kernel_means2d + tap, ray_transforms, colors.contiguous(),
                proj.opacities.contiguous(), proj.normals_cam,
                torch.zeros_like(proj.kernel_means2d), w, h, self.tile_size, offsets,
                flatten_ids, packed=True, distloss=True)
        out = render_colors.reshape(h, w, n_ch + 1)
        alpha = render_alphas.reshape(h, w)
        color = out[..., :n_ch]
        if background is not None:  # here, so (1 - alpha) and its gradient match torch's
            color = color + (1.0 - alpha)[..., None] * background.to(color)
        normals = render_normals.reshape(h, w, 3)  # camera frame, as gsplat renders them
        return RenderOutput2D(channels=color, depth=out[..., n_ch] / alpha.clamp_min(1e-10),
                              alpha=alpha, normals=normals,
                              distortion=render_distort.reshape(h, w))
