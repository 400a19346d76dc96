"""3D Gaussian Splatting base (Kerbl et al. 2023): anisotropic ellipsoids.

Colour is a sigmoid-activated RGB, plus spherical-harmonics bands 1..sh_degree for view-dependent
appearance (`bases/sh.py`, gsplat's convention; sh_degree 0 = view-independent, the default for
the evenly lit synthetic room). The semantic and instance features are view-independent.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from psplat.bases.base import GaussianBase, GaussianGeometry, ParamInit, knn_mean_distance
from psplat.bases.sh import num_sh_coeffs


class Gaussian3D(GaussianBase):
    primitive = "3dgs"

    def __init__(self, init_opacity: float = 0.5, init_scale: float = 0.5, lr_means: float = 1.6e-4,
                 lr_scales: float = 5e-3, lr_quats: float = 1e-3, lr_opacities: float = 5e-2,
                 lr_colors: float = 1e-2, sh_degree: int = 0, lr_sh_ratio: float = 0.05):
        num_sh_coeffs(sh_degree)  # validates the degree
        self.sh_degree = int(sh_degree)
        # Higher bands learn 20x slower than the base colour, as in 3DGS (shN lr = sh0 lr / 20).
        self.lr_sh_ratio = lr_sh_ratio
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
            **self.sh_params(n),
        }

    def sh_params(self, n: int) -> dict[str, ParamInit]:
        """Higher SH bands, zero at the start (the colour starts view-independent)."""
        if self.sh_degree == 0:
            return {}

        rest = torch.zeros(n, num_sh_coeffs(self.sh_degree) - 1, 3)
        return {"sh_rest": ParamInit(rest, self.lr["colors"] * self.lr_sh_ratio)}

    def activate(self, params):
        return GaussianGeometry(
            means=params["means"],
            quats=F.normalize(params["quats"], dim=-1),
            scales=torch.exp(params["scales"]),
            opacities=torch.sigmoid(params["opacities"]),
            colors=torch.sigmoid(params["colors"]),
            sh_rest=params.get("sh_rest"),
        )
