"""Surfel base: normals, pinned thickness, and the LI-GS-style planar initialisation."""

import math

import pytest
import torch

from psplat.bases import GaussianSurfel
from psplat.bases.planar_init import merge_planar_voxels
from psplat.bases.surfel import pca_normals, quats_with_normal
from psplat.core.rotations import quat_to_rotmat


def _tilted_plane(n_points: int, normal: torch.Tensor, side: float, seed: int = 0):
    """Points uniform on a side x side square through the origin with the given unit normal."""
    g = torch.Generator().manual_seed(seed)
    a = torch.linalg.qr(torch.stack([normal, torch.randn(3, generator=g), torch.randn(3, generator=g)], 1))[0]
    u, v = a[:, 1], a[:, 2]
    st = (torch.rand(n_points, 2, generator=g) - 0.5) * side
    return st[:, :1] * u + st[:, 1:] * v


def test_pca_normals_and_quats_put_the_normal_on_the_third_axis():
    normal = torch.nn.functional.normalize(torch.tensor([0.3, -0.5, 0.8]), dim=0)
    pts = _tilted_plane(400, normal, 1.0)
    n = pca_normals(pts, k=10)
    assert (n @ normal).abs().min() > 0.999
    rot = quat_to_rotmat(quats_with_normal(n))
    assert torch.allclose(rot[:, :, 2], n, atol=1e-5)
    assert torch.allclose(torch.linalg.det(rot), torch.ones(len(n)), atol=1e-5)


def test_planar_merge_finds_planted_plane_and_keeps_the_blob():
    # A 1 m x 1 m floor patch at z = 0.05 (inside one layer of 0.25 m voxels) plus a 3D blob.
    g = torch.Generator().manual_seed(1)
    floor = torch.cat([torch.rand(4000, 2, generator=g), torch.full((4000, 1), 0.05)], 1)
    blob = torch.rand(500, 3, generator=g) * 0.5 + torch.tensor([3.0, 3.0, 1.0])
    pts = torch.cat([floor, blob])
    cols = torch.cat([torch.full((4000, 3), 0.25), torch.full((500, 3), 0.75)])
    m = merge_planar_voxels(pts, cols, voxel=0.25, flatness=0.2, min_points=6, spread=1.5)

    assert m.means.shape[0] == 16  # the 4 x 4 floor voxels
    assert not m.kept[:4000].any() and m.kept[4000:].all()
    rot = quat_to_rotmat(m.quats)
    assert torch.allclose(rot[:, :, 2].abs(), torch.tensor([0.0, 0.0, 1.0]).expand(16, 3), atol=1e-4)
    assert torch.allclose(torch.linalg.det(rot), torch.ones(16), atol=1e-5)
    assert torch.allclose(m.means[:, 2], torch.full((16,), 0.05), atol=1e-6)
    assert torch.allclose(m.colors, torch.full((16, 3), 0.25))
    # Uniform on a 0.25 m square: std 0.25 / sqrt(12) per axis, times spread.
    # (250 points per voxel: the two sample eigenvalues split by several percent.)
    expected = 1.5 * 0.25 / math.sqrt(12)
    assert torch.allclose(m.scales, torch.full((16, 2), expected), rtol=0.15)
    assert abs(float(m.scales.mean()) / expected - 1) < 0.03
    # The surfel's first axis carries the first scale.
    assert (m.scales[:, 0] >= m.scales[:, 1]).all()


def test_planar_merge_rejects_bad_parameters():
    with pytest.raises(ValueError, match="voxel"):
        merge_planar_voxels(torch.rand(10, 3), torch.rand(10, 3), voxel=0.0)


def test_surfel_base_planar_init_replaces_flat_voxels_and_pins_thickness():
    g = torch.Generator().manual_seed(2)
    floor = torch.cat([torch.rand(2000, 2, generator=g), torch.full((2000, 1), 0.05)], 1)
    blob = torch.rand(300, 3, generator=g) * 0.5 + torch.tensor([3.0, 3.0, 1.0])
    pts, cols = torch.cat([floor, blob]), torch.rand(2300, 3, generator=g)
    base = GaussianSurfel(thickness=1e-3, init="planar",
                       planar={"voxel": 0.25, "flatness": 0.2, "min_points": 6, "spread": 1.5})
    params = base.init_params(pts, cols, scene_scale=1.0)
    n = params["means"].value.shape[0]
    assert n == 300 + 16
    assert {p.value.shape[0] for p in params.values()} == {n}
    geom = base.activate({k: torch.nn.Parameter(p.value) for k, p in params.items()})
    assert torch.allclose(geom.scales[:, 2], torch.full((n,), 1e-3))
    with pytest.raises(ValueError, match="init"):
        GaussianSurfel(init="voxels")
