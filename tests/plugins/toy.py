"""A toy base and a toy head, written as a user would write a plugin: this module plus
tests/plugins/conf/{base,head}/toy.yaml, and no edit anywhere else in psplat."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from psplat.bases.base import GaussianBase, GaussianGeometry, ParamInit
from psplat.heads.base import Head


class IsotropicGaussians(GaussianBase):
    """Round 3D Gaussians: one log-scale per Gaussian (drawn by any "3dgs" rasterizer)."""

    primitive = "3dgs"

    def __init__(self, radius: float, lr: float):
        self.radius, self.lr = radius, lr

    def init_params(self, points: Tensor, colors: Tensor, scene_scale: float) -> dict[str, ParamInit]:
        n = points.shape[0]
        return {"means": ParamInit(points.float(), self.lr * scene_scale),
                "scales": ParamInit(torch.full((n, 1), float(torch.log(torch.tensor(self.radius)))), self.lr),
                "opacities": ParamInit(torch.zeros(n), self.lr),
                "colors": ParamInit(torch.logit(colors.float().clamp(0.02, 0.98)), self.lr)}

    def activate(self, params) -> GaussianGeometry:
        n = params["means"].shape[0]
        quats = torch.zeros(n, 4, device=params["means"].device)
        quats[:, 0] = 1
        return GaussianGeometry(means=params["means"], quats=quats, scales=params["scales"].exp().expand(n, 3),
                                opacities=torch.sigmoid(params["opacities"]), colors=torch.sigmoid(params["colors"]))

    def view_colors(self, geom: GaussianGeometry, proj) -> Tensor:
        return geom.colors[proj.ids]


class BrightnessHead(Head):
    """Blends one per-Gaussian scalar and regresses it to the image's grey level."""

    key = "brightness"

    def __init__(self, feature_lr: float):
        super().__init__()
        self.feature_lr = feature_lr
        self.built_for_frames = None

    def init_params(self, points: Tensor) -> dict[str, ParamInit]:
        return {"brightness": ParamInit(torch.zeros(points.shape[0], 1), self.feature_lr)}

    def gaussian_channels(self, params, geom, ids: Tensor) -> Tensor:
        return torch.sigmoid(params["brightness"][ids])

    def decode(self, blended: Tensor) -> dict[str, Tensor]:
        return {"brightness": blended[..., 0]}

    def losses(self, maps, view) -> dict[str, Tensor]:
        return {"brightness": F.l1_loss(maps["brightness"], view["image"].mean(-1))}

    def gaussian_labels(self, params, geom) -> dict[str, Tensor]:
        return {"bright": (torch.sigmoid(params["brightness"][:, 0]) > 0.5).to(torch.uint8)}


def brightness_head(*, scene, seed: int, feature_lr: float) -> BrightnessHead:
    head = BrightnessHead(feature_lr)
    head.built_for_frames = scene.num_frames  # a factory sees the scene (class counts, frames...)
    return head
