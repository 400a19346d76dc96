"""The compiled (numba) 3DGS kernels against the pure-torch reference path.

Bitwise-equal fragment lists, renders and gradients within 1e-6, float64 gradcheck of the
hand-written compiled backward, and the kernel option.  The other rasterizer tests run with
the default kernel (numba where installed); the float64 brute-force reference is checked
against the torch kernel here as well, so CI covers both paths.
"""

from __future__ import annotations

import pytest
import torch

from psplat.rasterizers import numba_ewa
from psplat.rasterizers.torch_3dgs import TorchRasterizer, build_fragments, resolve_kernel
from tests.rasterizers.reference import render_reference
from tests.rasterizers.scenes import look_viewmat, random_scene
from tests.rasterizers.test_torch_3dgs import _camera

pytestmark = pytest.mark.skipif(not numba_ewa.available(), reason="numba not installed")
F64, F32 = torch.float64, torch.float32

# (seed, n, (w, h), dtype, scene options, camera options): float32 and float64, a rotated
# camera with skewless anisotropic focal lengths, a dense opaque scene (saturation cut), and
# Gaussians spilling over the image border.
CASES = {
    "f64_rotated": (1, 200, (40, 32), F64, {},
                    dict(viewmat=look_viewmat(0.3, -0.2, (0.4, -0.3, -0.5)), fx=34.0, fy=29.0,
                         cx=19.3, cy=17.1)),
    "f32_dense_opaque": (3, 400, (48, 40), F32,
                         dict(spread=(0.6, 0.5, 0.8), scale=(0.1, 0.4), opacity=(0.85, 1.0)), {}),
    "f32_wide_spread": (4, 600, (64, 48), F32, dict(spread=(3.0, 2.0, 1.0), scale=(0.02, 0.3)),
                        {}),
    "f64_low_opacity": (5, 300, (33, 21), F64, dict(opacity=(0.004, 0.05)), {}),
}


def _case(name):
    seed, n, (w, h), dtype, scene_kw, cam_kw = CASES[name]
    scene = [t.to(dtype) for t in random_scene(seed, n, 4, **scene_kw)]
    cam = _camera(w, h, dtype=dtype, **cam_kw)
    if "viewmat" in cam_kw:
        cam = _camera(w, h, dtype=dtype, **dict(cam_kw, viewmat=cam_kw["viewmat"].to(dtype)))
    return scene, cam


@pytest.mark.parametrize("name", list(CASES))
def test_fragment_lists_are_bitwise_equal(name):
    scene, cam = _case(name)
    with torch.no_grad():
        proj = TorchRasterizer(kernel="torch").project(*scene[:4], cam)
        ref = build_fragments(proj, 1 << 20, "torch")
        ours = build_fragments(proj, 1 << 20, "numba")
    assert ref.count > 1000  # a real list
    assert torch.equal(ours.crow, ref.crow) and torch.equal(ours.gid, ref.gid)
    for a, b in zip(ours.chunks, ref.chunks):  # and so every chunk the blend uses
        assert torch.equal(a.px, b.px) and torch.equal(a.py, b.py)
        assert torch.equal(a.start, b.start) and torch.equal(a.end, b.end)


def _saturated_fraction(name):
    scene, cam = _case(name)
    ref = render_reference(*[t.double() for t in scene], _camera(cam.width, cam.height))
    return float(ref["stopped"].double().mean())


def test_the_dense_case_exercises_the_saturation_cut():
    assert _saturated_fraction("f32_dense_opaque") > 0.2


def _render_and_grads(kernel, scene, cam, grad: bool):
    leaves = [t.clone().requires_grad_(grad) for t in scene]
    bg = torch.linspace(-0.3, 0.4, 4, dtype=scene[0].dtype).requires_grad_(grad)
    rast = TorchRasterizer(kernel=kernel, chunk_size=5000)  # several chunks on the torch path
    with torch.set_grad_enabled(grad):
        proj = rast.project(*leaves[:4], cam)
        if grad:
            proj.means2d.retain_grad()
        out = rast.render(proj, leaves[4][proj.ids], bg)
    if not grad:
        return out, []
    w = torch.randn(out.channels.shape, generator=torch.Generator().manual_seed(0)).to(bg)
    ((out.channels * w).sum() + 0.1 * out.depth.sum() + out.alpha.square().sum()).backward()
    return out, [t.grad for t in leaves] + [bg.grad, proj.means2d.grad]


@pytest.mark.parametrize("grad", [False, True], ids=["no_grad", "grad"])
@pytest.mark.parametrize("name", ["f64_rotated", "f32_dense_opaque"])
def test_renders_and_gradients_match_the_torch_path(name, grad):
    scene, cam = _case(name)
    ref, ref_grads = _render_and_grads("torch", scene, cam, grad)
    out, grads = _render_and_grads("numba", scene, cam, grad)
    for key in ("channels", "depth", "alpha"):
        a, b = getattr(out, key), getattr(ref, key)
        assert a.dtype == b.dtype and a.shape == b.shape
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-6)
    assert out.channels.requires_grad == grad
    for g, g_ref in zip(grads, ref_grads):
        scale = float(g_ref.abs().max())
        torch.testing.assert_close(g, g_ref, atol=1e-6 * max(scale, 1.0), rtol=1e-5)


def test_both_kernels_match_the_float64_brute_force_reference():
    scene, cam = _case("f64_rotated")
    ref = render_reference(*scene, cam)
    for kernel in ("torch", "numba"):
        rast = TorchRasterizer(kernel=kernel)
        out = rast.render(rast.project(*scene[:4], cam), scene[4][torch.tensor(ref["ids"])])
        torch.testing.assert_close(out.channels, ref["channels"], atol=1e-9, rtol=0)
        torch.testing.assert_close(out.alpha, ref["alpha"], atol=1e-9, rtol=0)


def test_compiled_backward_gradcheck_float64():
    """EWABlend alone (fixed fragment list) in float64, every differentiable input."""
    scene = random_scene(2, 6, 3, spread=(0.5, 0.4, 0.3), scale=(0.15, 0.35),
                         opacity=(0.3, 0.8))
    cam = _camera(12, 9, fx=12.0)
    rast = TorchRasterizer(kernel="numba")
    with torch.no_grad():
        proj = rast.project(*scene[:4], cam)
        frags = rast.fragments(proj)
    params = torch.cat([proj.means2d, proj.conics, proj.opacities[:, None]], -1)
    # away from the clamps and thresholds, which gradcheck's finite differences would cross
    assert bool((params[:, 5] < 0.9).all()) and frags.count > 50
    inputs = (params.clone().requires_grad_(True), proj.depths.clone().requires_grad_(True),
              scene[4][proj.ids].clone().requires_grad_(True))

    def fn(p, z, c):
        return numba_ewa.EWABlend.apply(p, z, c, frags.crow, frags.gid, cam.width, 0.999)

    assert torch.autograd.gradcheck(fn, inputs, eps=1e-6, atol=1e-7, rtol=1e-5)


def test_kernel_option():
    assert resolve_kernel("auto", "T") == "numba"  # installed here
    assert resolve_kernel(None, "T") == "numba"
    assert TorchRasterizer().kernel == "numba"
    assert TorchRasterizer(kernel="torch").kernel == "torch"
    with pytest.raises(ValueError, match="rasterizer.for_3dgs.kernel"):
        TorchRasterizer(kernel="cuda")


def test_missing_numba_falls_back_or_names_the_fix(monkeypatch):
    monkeypatch.setattr(numba_ewa, "available", lambda: False)
    assert TorchRasterizer().kernel == "torch"  # auto: the reference path
    with pytest.raises(ImportError, match="pip install numba"):
        TorchRasterizer(kernel="numba")


def test_no_grad_render_needs_no_fragment_list():
    """A no-grad render of a fresh Projection composites straight from the boxes (nothing
    cached); with the list already built it blends the list: the two agree."""
    scene, cam = _case("f32_dense_opaque")
    rast = TorchRasterizer(kernel="numba")
    with torch.no_grad():
        proj = rast.project(*scene[:4], cam)
        direct = rast.render(proj, scene[4][proj.ids])
        assert not proj.cache  # no fragment list was built
        rast.fragments(proj)
        listed = rast.render(proj, scene[4][proj.ids])
    for key in ("channels", "depth", "alpha"):
        torch.testing.assert_close(getattr(direct, key), getattr(listed, key), atol=1e-6,
                                   rtol=1e-6)
