"""3D Gaussian Splatting base (Kerbl et al. 2023): anisotropic ellipsoids, view-independent colour.

Colour is a sigmoid-activated RGB (SH degree 0): the method's semantic and instance features are
view-independent, and so are the appearances of the shipped synthetic scene.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from psplat.bases.base import BASES, GaussianBase, GaussianGeometry, ParamInit, knn_mean_distance


@BASES.register("3dgs")
class Gaussian3D(GaussianBase):
    primitive = "3dgs"

    def __init__(self, init_opacity: float = 0.5, init_scale: float = 1.0, lr_means: float = 1.6e-4,
                 lr_scales: float = 5e-3, lr_quats: float = 1e-3, lr_opacities: float = 5e-2,
                 lr_colors: float = 1e-2):
        self.init_opacity = init_opacity
        self.init_scale = init_scale
        self.lr = dict(means=lr_means, scales=lr_scales, quats=lr_quats, opacities=lr_opacities,
                       colors=lr_colors)

    def init_params(self, points, colors, scene_scale):
        n = points.shape[0]
        dist = knn_mean_distance(points) * self.init_scale
        quats = torch.zeros(n, 4)
        quats[:, 0] = 1.0
        return {
            # means' lr scales with the scene like in 3DGS/gsplat
            "means": ParamInit(points.float(), self.lr["means"] * scene_scale),
            "scales": ParamInit(torch.log(dist)[:, None].repeat(1, 3), self.lr["scales"]),
            "quats": ParamInit(quats, self.lr["quats"]),
            "opacities": ParamInit(torch.full((n,), float(torch.logit(torch.tensor(self.init_opacity)))),
                                   self.lr["opacities"]),
            "colors": ParamInit(torch.logit(colors.float().clamp(0.02, 0.98)), self.lr["colors"]),
        }

    def activate(self, params):
        return GaussianGeometry(
            means=params["means"],
            quats=F.normalize(params["quats"], dim=-1),
            scales=torch.exp(params["scales"]),
            opacities=torch.sigmoid(params["opacities"]),
            colors=torch.sigmoid(params["colors"]),
        )
