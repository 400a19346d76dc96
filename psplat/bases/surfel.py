"""LI-GS-style Gaussian surfels (the paper's default base).

A surfel is a 3D Gaussian flattened onto its surface: the third scale is pinned near zero, so
the Gaussian's shortest axis (the rotation's third column) is the surface normal.  Surfels are
initialised from the RGB-D points with normals estimated from the depth points (PCA over
nearest neighbours; their sign does not matter, a flat Gaussian has no front); with
`init="planar"` (the default) every flat voxel of the cloud first becomes one larger surfel,
LI-GS's plane-constrained initialisation in light form (`planar_init.py`).  They are supervised by the sensor depth (L1 on valid pixels) and by the consistency between the
rendered normals and the normals of the rendered depth.

Which primitive it renders with, and why: the **3DGS EWA path** ("3dgs").  A flattened Gaussian
is still a 3D Gaussian, so both backends (the torch reference and gsplat's 3DGS kernels) draw
it unchanged, and its normal is blended as three more channels by the same compositing pass.
That keeps surfels available wherever 3DGS is, at the cost of the EWA's affine approximation
for strongly tilted surfels (2DGS's ray-splat intersection is exact there; use `base=2dgs` for
that).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from psplat.bases.base import GaussianGeometry, ParamInit
from psplat.bases.gs3d import Gaussian3D
from psplat.bases.planar_init import merge_planar_voxels
from psplat.core.geometry import depth_to_normals
from psplat.core.rotations import quat_to_rotmat


def pca_normals(points: Tensor, k: int = 10) -> Tensor:
    """[P, 3] -> [P, 3] unit normals: the smallest principal axis of each point's k neighbours."""
    from scipy.spatial import cKDTree

    pts = points.detach().cpu().double()
    _, idx = cKDTree(pts.numpy()).query(pts.numpy(), k=k)
    nb = pts[torch.from_numpy(idx)]  # [P, k, 3]
    nb = nb - nb.mean(1, keepdim=True)
    cov = nb.transpose(1, 2) @ nb
    _, vecs = torch.linalg.eigh(cov)  # ascending eigenvalues
    return vecs[:, :, 0].float().to(points.device)


def quats_with_normal(normals: Tensor) -> Tensor:
    """[P, 3] unit normals -> [P, 4] wxyz rotations whose third column is the normal."""
    z = torch.tensor([0.0, 0.0, 1.0], device=normals.device)
    axis = torch.cross(z.expand_as(normals), normals, dim=-1)
    s = axis.norm(dim=-1, keepdim=True)
    c = (normals * z).sum(-1, keepdim=True)
    angle = torch.atan2(s, c)
    axis = torch.where(s > 1e-8, axis / s.clamp_min(1e-12), torch.tensor([1.0, 0.0, 0.0], device=normals.device))
    half = angle / 2
    return torch.cat([torch.cos(half), axis * torch.sin(half)], dim=-1)


def camera_normals(quats: Tensor, means: Tensor, viewmat: Tensor) -> Tensor:
    """Surfel normals [M, 3] in camera coordinates, flipped to face the camera."""
    n_world = quat_to_rotmat(quats)[:, :, 2]
    n_cam = n_world @ viewmat[:3, :3].T
    p_cam = means @ viewmat[:3, :3].T + viewmat[:3, 3]
    flip = ((n_cam * p_cam).sum(-1, keepdim=True) > 0).float()
    return n_cam * (1 - 2 * flip)


class GaussianSurfel(Gaussian3D):
    primitive = "3dgs"

    def __init__(self, thickness: float = 1e-3, normal_knn: int = 10, init: str = "points",
                 planar: dict | None = None, **kwargs):
        super().__init__(**kwargs)
        if init not in ("points", "planar"):
            raise ValueError(f"base.params.init must be 'points' or 'planar', got '{init}'")
        self.thickness = thickness
        self.normal_knn = normal_knn
        self.init = init
        self.planar = dict(planar or {})

    def init_params(self, points, colors, scene_scale):
        params = self._point_params(points, colors, scene_scale)
        if self.init == "points":
            return params
        merged = merge_planar_voxels(points, colors, **self.planar)
        m = merged.means.shape[0]
        thin = torch.full((m, 1), self.thickness)
        extra = {
            "means": merged.means,
            "scales": torch.log(torch.cat([merged.scales.clamp_min(1e-4), thin], dim=1)),
            "quats": merged.quats,
            "opacities": torch.full((m,), float(torch.logit(torch.tensor(self.init_opacity)))),
            "colors": torch.logit(merged.colors.clamp(0.02, 0.98)),
            **{k: p.value for k, p in self.sh_params(m).items()},
        }
        return {k: ParamInit(torch.cat([p.value[merged.kept], extra[k].to(p.value)]), p.lr)
                for k, p in params.items()}

    def _point_params(self, points, colors, scene_scale):
        """One surfel per point: kNN size in-plane, PCA normal of the point's neighbours."""
        params = super().init_params(points, colors, scene_scale)
        normals = pca_normals(points, self.normal_knn)
        params["quats"] = ParamInit(quats_with_normal(normals), self.lr["quats"])
        scales = params["scales"].value.clone()
        scales[:, 2] = math.log(self.thickness)  # not used: the third scale is pinned
        params["scales"] = ParamInit(scales, self.lr["scales"])
        return params

    def activate(self, params):
        raw = torch.exp(params["scales"])
        # Pin the normal axis: flat Gaussians whatever the optimiser or densifier does to it.
        scales = torch.cat([raw[:, :2], torch.full_like(raw[:, 2:], self.thickness)], dim=-1)
        return GaussianGeometry(means=params["means"], quats=F.normalize(params["quats"], dim=-1),
                                scales=scales, opacities=torch.sigmoid(params["opacities"]),
                                colors=torch.sigmoid(params["colors"]), sh_rest=params.get("sh_rest"))

    def extra_channels(self, geom: GaussianGeometry, proj) -> dict[str, Tensor]:
        ids = proj.ids
        return {"normals": camera_normals(geom.quats.index_select(0, ids), geom.means.index_select(0, ids),
                                           proj.camera.viewmat)}

    def geometry_losses(self, maps, view) -> dict[str, Tensor]:
        return surface_losses(maps["depth"], maps["alpha"], maps["normals"], view["depth"], view["K"])


#: sensor-depth L1 only where the render is mostly opaque (α > 0.5: the surface, not a fringe);
#: the same threshold as the warp term's valid pixels (psplat/losses/criterion.py).
DEPTH_ALPHA_MIN = 0.5


def surface_losses(depth: Tensor, alpha: Tensor, normals: Tensor, sensor_depth: Tensor, K: Tensor
                   ) -> dict[str, Tensor]:
    """Unweighted {'depth': L1 to sensor depth, 'normal': 1 - cos(rendered normal, normal of rendered depth)}.

    depth, alpha, sensor_depth [H, W]; normals [H, W, 3] blended camera-space normals; K [3, 3].
    """
    # Rendered depth is Σ w z / max(α, ε): where α is small it is the depth of a few faint
    # Gaussians, scaled up by 1/α (so is its gradient). Those pixels are left out of the L1.
    valid = (sensor_depth > 0) & (alpha.detach() > DEPTH_ALPHA_MIN)
    depth_l1 = (depth - sensor_depth).abs()[valid].mean() if valid.any() else depth.sum() * 0
    n_depth = depth_to_normals(depth, K)  # zero where undefined (edges, borders)
    ok = n_depth.norm(dim=-1) > 0.5
    n_rend = F.normalize(normals, dim=-1)
    cos = (n_rend * n_depth).sum(-1)
    normal = (1 - cos)[ok].mean() if ok.any() else normals.sum() * 0
    return {"depth": depth_l1, "normal": normal}
