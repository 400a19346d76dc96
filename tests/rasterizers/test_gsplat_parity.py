"""Same scenes through the gsplat CUDA backend and the torch backend (CUDA machines only)."""

from __future__ import annotations

import pytest
import torch

from psplat.core.cameras import Camera
from psplat.rasterizers import GsplatRasterizer, TorchRasterizer

pytestmark = [pytest.mark.cuda,
              pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")]


def _scene(seed: int, n: int, n_ch: int, opacity: tuple[float, float]):
    gen = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=gen) * torch.tensor([1.2, 0.9, 0.7]) + torch.tensor(
        [0.0, 0.0, 4.0])
    quats = torch.randn(n, 4, generator=gen)
    scales = 0.02 + 0.15 * torch.rand(n, 3, generator=gen)
    opac = opacity[0] + (opacity[1] - opacity[0]) * torch.rand(n, generator=gen)
    colors = torch.randn(n, n_ch, generator=gen)
    return means, quats, scales, opac, colors


def _camera(width: int, height: int) -> Camera:
    K = torch.tensor([[0.9 * width, 0.0, width / 2 + 0.3], [0.0, 0.9 * width, height / 2 - 0.2],
                      [0.0, 0.0, 1.0]])
    c2w = torch.eye(4)
    c2w[:3, 3] = torch.tensor([0.1, -0.05, -0.2])
    return Camera.from_c2w(c2w, K, width, height)


def _run(rast, scene, cam, device, dtype):
    leaves = [t.to(device, dtype).requires_grad_(True) for t in scene]
    bg = torch.linspace(0.0, 1.0, scene[4].shape[1], device=device, dtype=dtype)
    proj = rast.project(*leaves[:4], cam.to(device))
    out = rast.render(proj, leaves[4][proj.ids], bg)
    gen = torch.Generator().manual_seed(1)
    w = torch.randn(out.channels.shape, generator=gen).to(device, dtype)
    ((out.channels * w).sum() + 0.1 * out.depth.sum() + out.alpha.sum()).backward()
    res = {k: getattr(out, k).detach().double().cpu() for k in ("channels", "depth", "alpha")}
    res["grads"] = [t.grad.double().cpu() for t in leaves]
    res["ids"] = proj.ids.cpu()
    return res


def _compare(scene, cam, atol, grad_rtol):
    ours = _run(TorchRasterizer(), scene, cam, "cpu", torch.float64)
    theirs = _run(GsplatRasterizer(), scene, cam, "cuda", torch.float32)
    # gsplat's radii are 3.33 sigma (ours 3): its visible set may only be larger
    assert set(ours["ids"].tolist()) <= set(theirs["ids"].tolist())
    torch.testing.assert_close(theirs["channels"], ours["channels"], atol=atol, rtol=0)
    torch.testing.assert_close(theirs["alpha"], ours["alpha"], atol=atol, rtol=0)
    solid = ours["alpha"] > 0.05  # expected depth is ill-conditioned where alpha ~ 0
    torch.testing.assert_close(theirs["depth"][solid], ours["depth"][solid], atol=atol * 50,
                               rtol=1e-4)
    for g_theirs, g_ours in zip(theirs["grads"], ours["grads"]):
        err = (g_theirs - g_ours).norm() / g_ours.norm().clamp_min(1e-12)
        assert err < grad_rtol, float(err)


def test_parity_low_opacity_exact_rules():
    # opacity <= 0.35: alpha >= 1/255 implies d2 <= 9, so both backends apply identical rules
    _compare(_scene(0, 300, 3, (0.05, 0.35)), _camera(64, 48), atol=2e-4, grad_rtol=2e-3)


def test_parity_many_channels():
    _compare(_scene(1, 500, 48, (0.05, 0.35)), _camera(80, 60), atol=2e-4, grad_rtol=2e-3)


def test_parity_opaque_scene_within_fringe_tolerance():
    # with high opacities gsplat also blends the 3-3.33 sigma fringe (alpha <= 0.011 each)
    scene = _scene(2, 400, 3, (0.5, 1.0))
    cam = _camera(64, 48)
    ours = _run(TorchRasterizer(), scene, cam, "cpu", torch.float64)
    theirs = _run(GsplatRasterizer(), scene, cam, "cuda", torch.float32)
    assert (theirs["alpha"] - ours["alpha"]).abs().max() < 0.05
    assert (theirs["channels"] - ours["channels"]).abs().mean() < 5e-3


def test_projection_fields_match():
    scene = _scene(3, 200, 3, (0.05, 0.35))
    cam = _camera(64, 48)
    ours = TorchRasterizer().project(*scene[:4], cam)
    theirs = GsplatRasterizer().project(*[t.cuda() for t in scene[:4]], cam.to("cuda"))
    common = torch.isin(theirs.ids.cpu(), ours.ids)
    assert common.sum() == ours.num_visible
    torch.testing.assert_close(theirs.means2d.detach().cpu()[common], ours.means2d.detach(),
                               atol=1e-3, rtol=1e-5)
    torch.testing.assert_close(theirs.conics.detach().cpu()[common], ours.conics.detach(),
                               atol=1e-4, rtol=1e-3)
    torch.testing.assert_close(theirs.depths.detach().cpu()[common], ours.depths.detach(),
                               atol=1e-5, rtol=1e-5)
    assert theirs.radii.dtype == ours.radii.dtype == torch.int32
