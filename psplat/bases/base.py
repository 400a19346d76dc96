"""What a Gaussian base is: the per-Gaussian tensors it owns and how they activate."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from psplat.bases.sh import camera_center, sh_colors


@dataclass
class GaussianGeometry:
    """Activated Gaussians, ready for a rasterizer."""

    means: Tensor  # [N, 3] world
    quats: Tensor  # [N, 4] wxyz, unit
    scales: Tensor  # [N, 3] > 0
    opacities: Tensor  # [N] in [0, 1]
    colors: Tensor  # [N, 3] in [0, 1]: the view-independent (SH degree 0) colour
    sh_rest: Tensor | None = None  # [N, (d+1)^2 - 1, 3] higher SH bands (bases.sh), None = degree 0


@dataclass(frozen=True)
class ParamInit:
    value: Tensor  # [N, ...] raw (pre-activation) value
    lr: float


class GaussianBase(ABC):
    """A base declares its tensors (`init_params`) and their activation (`activate`).

    `primitive` names what the rasterizer must be able to draw ("3dgs" ellipsoids, "2dgs"
    disks); a rasterizer lists the primitives it supports and the module checks the pair at
    start-up.
    """

    primitive: ClassVar[str]

    @abstractmethod
    def init_params(self, points: Tensor, colors: Tensor, scene_scale: float) -> dict[str, ParamInit]:
        """points [P, 3], colors [P, 3] in [0, 1] -> raw per-Gaussian tensors with their lr."""

    @abstractmethod
    def activate(self, params) -> GaussianGeometry:
        """Raw store entries -> activated geometry."""

    def view_colors(self, geom: GaussianGeometry, proj) -> Tensor:
        """RGB of the visible Gaussians seen from proj.camera [M, 3] (view-dependent with SH)."""
        if geom.sh_rest is None:
            return geom.colors.index_select(0, proj.ids)

        ids = proj.ids
        return sh_colors(geom.colors.index_select(0, ids), geom.sh_rest.index_select(0, ids),
                         geom.means.index_select(0, ids),
                         camera_center(proj.camera.viewmat))

    def extra_channels(self, geom: GaussianGeometry, proj) -> dict[str, Tensor]:
        """Per-visible-Gaussian channels the base blends besides RGB (e.g. surfel normals) [M, C]."""
        return {}

    def geometry_losses(self, render, view) -> dict[str, Tensor]:
        """Base-specific regularisers (unweighted); weights live in conf/loss."""
        return {}


def knn_mean_distance(points: Tensor, k: int = 3) -> Tensor:
    """[P, 3] -> [P] mean distance to the k nearest neighbours (initial Gaussian size)."""
    from scipy.spatial import cKDTree

    pts = points.detach().cpu().double().numpy()
    dist, _ = cKDTree(pts).query(pts, k=k + 1)
    d = torch.from_numpy(dist[:, 1:].mean(axis=1)).float()
    return d.clamp_min(1e-4).to(points.device)
