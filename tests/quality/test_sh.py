"""SH colour: gsplat's basis and evaluation (its torch reference as oracle), orthonormality,
the degree-0 model unchanged, and view dependence through the base."""

from __future__ import annotations

import math

import pytest
import torch

from psplat.bases.gs3d import Gaussian3D
from psplat.bases.sh import SH_C0, camera_center, num_sh_coeffs, sh_basis, sh_colors, to_gsplat_coeffs
from psplat.core.cameras import Camera

gsplat_ref = pytest.importorskip("gsplat.cuda._torch_impl")


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_basis_matches_gsplat(degree):
    dirs = torch.randn(500, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(degree))
    ours = sh_basis(degree, dirs * 3.7)  # any length: normalised inside, as gsplat does
    ref = gsplat_ref._eval_sh_bases_fast(num_sh_coeffs(degree), torch.nn.functional.normalize(dirs, dim=-1))
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-12)


def test_basis_hand_worked_and_orthonormal():
    # Along +x: Y_00 = 1/(2 sqrt(pi)); band 1 = (-C1 y, C1 z, -C1 x) = (0, 0, -sqrt(3/(4 pi))).
    b = sh_basis(1, torch.tensor([[2.0, 0.0, 0.0]], dtype=torch.float64))[0]
    torch.testing.assert_close(b, torch.tensor([0.5 / math.sqrt(math.pi), 0, 0, -math.sqrt(3 / (4 * math.pi))],
                                               dtype=torch.float64))
    # Orthonormal on the sphere: (4 pi / N) B^T B ~ I (Monte Carlo, N = 400k uniform directions).
    dirs = torch.randn(400_000, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    B = sh_basis(3, dirs)
    gram = (4 * math.pi / len(dirs)) * B.T @ B
    torch.testing.assert_close(gram, torch.eye(16, dtype=torch.float64), rtol=0, atol=0.02)


def test_colours_match_gsplat_evaluation():
    g = torch.Generator().manual_seed(1)
    n, degree = 200, 3
    base = torch.rand(n, 3, dtype=torch.float64, generator=g) * 0.6 + 0.2
    rest = 0.05 * torch.randn(n, num_sh_coeffs(degree) - 1, 3, dtype=torch.float64, generator=g)
    means = torch.randn(n, 3, dtype=torch.float64, generator=g)
    campos = torch.tensor([0.3, -1.0, 2.0], dtype=torch.float64)
    ours = sh_colors(base, rest, means, campos)
    # gsplat's rasterization: colors = SH(means - campos) + 0.5, clamped.
    ref = gsplat_ref._spherical_harmonics(degree, means - campos, to_gsplat_coeffs(base, rest)) + 0.5
    torch.testing.assert_close(ours, ref.clamp(0, 1), rtol=0, atol=1e-12)
    assert to_gsplat_coeffs(base, rest)[:, 0].mul(SH_C0).add(0.5).sub(base).abs().max() < 1e-12


def test_camera_center_inverts_the_view_matrix():
    c2w = torch.eye(4, dtype=torch.float64)
    c2w[:3, :3] = torch.linalg.matrix_exp(torch.tensor([[0, -0.3, 0.2], [0.3, 0, -0.1], [-0.2, 0.1, 0]],
                                                       dtype=torch.float64))
    c2w[:3, 3] = torch.tensor([1.0, 2.0, -0.5])
    torch.testing.assert_close(camera_center(torch.linalg.inv(c2w)), c2w[:3, 3])


class _Proj:
    def __init__(self, ids, camera):
        self.ids, self.camera = ids, camera


def _camera_at(x: float) -> Camera:
    c2w = torch.eye(4)
    c2w[:3, 3] = torch.tensor([x, 0.0, -3.0])
    return Camera.from_c2w(c2w, torch.tensor([[50.0, 0, 20], [0, 50.0, 15], [0, 0, 1]]), 40, 30)


def test_degree_zero_is_the_old_model_and_higher_degrees_are_view_dependent():
    pts, cols = torch.rand(50, 3), torch.rand(50, 3)
    plain = Gaussian3D(sh_degree=0)
    params0 = {k: p.value for k, p in plain.init_params(pts, cols, 1.0).items()}
    assert "sh_rest" not in params0
    geom0 = plain.activate(params0)
    ids = torch.arange(0, 50, 2)
    torch.testing.assert_close(plain.view_colors(geom0, _Proj(ids, _camera_at(0.0))), geom0.colors[ids])

    shiny = Gaussian3D(sh_degree=2)
    init = shiny.init_params(pts, cols, 1.0)
    assert init["sh_rest"].value.shape == (50, 8, 3) and not init["sh_rest"].value.any()
    assert init["sh_rest"].lr == pytest.approx(init["colors"].lr / 20)
    params = {k: p.value.clone() for k, p in init.items()}
    geom = shiny.activate(params)
    # Zero higher bands: the same colour from every camera.
    torch.testing.assert_close(shiny.view_colors(geom, _Proj(ids, _camera_at(-2.0))), geom.colors[ids])
    params["sh_rest"] = 0.1 * torch.randn(50, 8, 3)
    geom = shiny.activate(params)
    left = shiny.view_colors(geom, _Proj(ids, _camera_at(-2.0)))
    right = shiny.view_colors(geom, _Proj(ids, _camera_at(2.0)))
    assert (left - right).abs().max() > 0.01
    with pytest.raises(ValueError, match="sh_degree"):
        Gaussian3D(sh_degree=4)


def test_sh_fits_a_view_dependent_colour():
    # One Gaussian seen from many directions; its target colour varies with direction as a
    # degree-1 function: degree 1 fits it, degree 0 cannot (gradients reach sh_rest).
    g = torch.Generator().manual_seed(2)
    dirs = torch.nn.functional.normalize(torch.randn(64, 3, generator=g), dim=-1)
    target = (0.5 + 0.2 * dirs[:, :1] * torch.tensor([1.0, -0.5, 0.3])).clamp(0, 1)  # [64, 3]
    errors = {}
    for degree in (0, 1):
        base = torch.zeros(1, 3, requires_grad=True)
        rest = torch.zeros(1, num_sh_coeffs(degree) - 1, 3, requires_grad=True)
        opt = torch.optim.Adam([base, rest], lr=0.05)
        for _ in range(300):
            # Gaussian at -d seen from the origin: viewing direction d.
            pred = sh_colors(torch.sigmoid(base).expand(64, 3), rest.expand(64, -1, 3), -dirs, torch.zeros(3))
            loss = (pred - target).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        errors[degree] = float(loss)
    assert errors[1] < 1e-5 < errors[0]
