"""LI-GS-style planar initialisation: one surfel per flat voxel of the RGB-D cloud.

LI-GS turns its LiDAR cloud into plane-constrained Gaussian mixtures and initialises its surfels
from them, so flat regions start with a few large surfels instead of one per point.  This is the
light version for an RGB-D cloud: points are binned into voxels; a voxel whose points are flat
(thickness over in-plane spread below `flatness`) and numerous enough becomes one surfel with the
voxel's mean, normal, in-plane spread and mean colour; the points of the other voxels stay
individual Gaussians.  Written here: no library merges a cloud into planar surfels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor


@dataclass
class PlanarMerge:
    """Result of `merge_planar_voxels`: M merged surfels, and the points left as they were."""

    means: Tensor    # [M, 3] voxel means
    colors: Tensor   # [M, 3] mean colours
    quats: Tensor    # [M, 4] wxyz; the rotation's third column is the voxel's normal
    scales: Tensor   # [M, 2] in-plane standard deviations (metres), larger first
    kept: Tensor     # [P] bool: points not merged (their voxel is not flat, or too sparse)


def _rotmats_to_quats(rot: Tensor) -> Tensor:
    """[M, 3, 3] proper rotations -> [M, 4] wxyz (scipy's conversion; it returns xyzw)."""
    from scipy.spatial.transform import Rotation

    if rot.shape[0] == 0:
        return torch.zeros(0, 4)
    xyzw = Rotation.from_matrix(rot.double().numpy()).as_quat()
    return torch.from_numpy(np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)).float()


def merge_planar_voxels(points: Tensor, colors: Tensor, voxel: float = 0.3, flatness: float = 0.2,
                        min_points: int = 6, spread: float = 1.5) -> PlanarMerge:
    """points, colors [P, 3] -> one surfel per flat voxel (see module docstring).

    voxel: cube side (metres).  flatness: largest allowed sqrt(λ_min / λ_mid) of a voxel's point
    covariance.  min_points: fewest points for a voxel to be merged.  spread: surfel σ as a
    multiple of the points' in-plane standard deviation (>1 so neighbouring surfels overlap).
    """
    if voxel <= 0 or flatness <= 0 or min_points < 3 or spread <= 0:
        raise ValueError(f"planar init needs voxel > 0, flatness > 0, min_points >= 3, spread > 0; "
                         f"got voxel={voxel}, flatness={flatness}, min_points={min_points}, spread={spread}")
    pts = points.detach().cpu().double()
    cells = torch.floor(pts / voxel).long()
    _, inverse, counts = torch.unique(cells, dim=0, return_inverse=True, return_counts=True)
    v = counts.shape[0]
    n = counts.double()[:, None]
    mean = torch.zeros(v, 3, dtype=torch.float64).index_add_(0, inverse, pts) / n
    d = pts - mean[inverse]
    cov = torch.zeros(v, 3, 3, dtype=torch.float64).index_add_(0, inverse, d[:, :, None] * d[:, None, :])
    cov = cov / n[:, :, None]
    evals, evecs = torch.linalg.eigh(cov)  # ascending: column 0 is the normal
    evals = evals.clamp_min(0)
    flat = (counts >= min_points) & (evals[:, 0] <= flatness**2 * evals[:, 1]) & (evals[:, 1] > 0)

    # Columns (largest in-plane axis, second axis, normal), made right-handed.
    rot = torch.stack([evecs[:, :, 2], evecs[:, :, 1], evecs[:, :, 0]], dim=-1)[flat]
    rot[:, :, 2] *= torch.sign(torch.linalg.det(rot))[:, None]
    col_sum = torch.zeros(v, 3, dtype=torch.float64).index_add_(0, inverse, colors.detach().cpu().double())
    return PlanarMerge(
        means=mean[flat].float(),
        colors=(col_sum / n)[flat].float(),
        quats=_rotmats_to_quats(rot),
        scales=(spread * evals[flat][:, [2, 1]].sqrt()).float(),
        kept=~flat[inverse],
    )
