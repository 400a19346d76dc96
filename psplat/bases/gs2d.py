"""2D Gaussian Splatting base (Huang et al., SIGGRAPH 2024): oriented planar disks.

Rendered by ray-splat intersection (the "2dgs" primitive: `rasterizers/torch_2dgs.py`, or
gsplat's 2DGS kernels), which gives exact per-pixel depth and normals.  Regularised by the
2DGS depth distortion and depth-normal consistency terms, plus an L1 to the sensor depth
since we have RGB-D (weights in conf/loss: distortion, normal, depth).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from psplat.bases.base import GaussianGeometry, ParamInit
from psplat.bases.gs3d import Gaussian3D
from psplat.bases.surfel import pca_normals, quats_with_normal, surface_losses


class Gaussian2D(Gaussian3D):
    primitive = "2dgs"

    def __init__(self, normal_knn: int = 10, init_scale: float = 1.0, **kwargs):
        # init_scale 1.0 (3DGS: 0.5): flat disks need their full size or they leave holes at grazing views
        super().__init__(init_scale=init_scale, **kwargs)
        self.normal_knn = normal_knn

    def init_params(self, points, colors, scene_scale):
        params = super().init_params(points, colors, scene_scale)
        # Disks start tangent to the surface the depth points lie on.
        params["quats"] = ParamInit(quats_with_normal(pca_normals(points, self.normal_knn)), self.lr["quats"])
        scales = params["scales"].value.clone()
        scales[:, 2] = math.log(1e-3)  # unused by the 2DGS rasterizer; kept for the densifier's layout
        params["scales"] = ParamInit(scales, self.lr["scales"])
        return params

    def activate(self, params):
        return GaussianGeometry(means=params["means"], quats=F.normalize(params["quats"], dim=-1),
                                scales=torch.exp(params["scales"]), opacities=torch.sigmoid(params["opacities"]),
                                colors=torch.sigmoid(params["colors"]), sh_rest=params.get("sh_rest"))

    def geometry_losses(self, maps, view):
        # Rendered normals are camera-frame (psplat.rasterizers.types.RenderOutput), as the term needs.
        terms = surface_losses(maps["depth"], maps["alpha"], maps["normals"], view["depth"], view["K"])
        terms["distortion"] = maps["distortion"].mean()
        return terms
