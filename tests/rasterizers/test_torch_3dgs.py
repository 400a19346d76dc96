"""TorchRasterizer against the brute-force float64 reference (tests/rasterizers/reference.py)."""

from __future__ import annotations

import math

import pytest
import torch

from psplat.core.cameras import Camera
from psplat.rasterizers import Rasterizer, TorchRasterizer
from tests.rasterizers.reference import render_reference
from tests.rasterizers.scenes import check_early_stop, culling_scene
from tests.rasterizers.scenes import look_viewmat as _look_viewmat
from tests.rasterizers.scenes import random_scene as _random_scene
from tests.rasterizers.scenes import render as _render

F64 = torch.float64


def _camera(width: int, height: int, *, fx: float = 30.0, fy: float | None = None,
            viewmat: torch.Tensor | None = None, cx: float | None = None,
            cy: float | None = None, dtype=F64) -> Camera:
    fy = fx if fy is None else fy
    cx = width / 2 if cx is None else cx
    cy = height / 2 if cy is None else cy
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=dtype)
    return Camera(torch.eye(4, dtype=dtype) if viewmat is None else viewmat, K, width, height)


def _assert_matches_reference(scene, cam, background=None, atol=1e-5):
    proj, out = _render(TorchRasterizer(), scene, cam, background)
    ref = render_reference(*scene, cam, background)
    assert proj.ids.tolist() == ref["ids"]
    torch.testing.assert_close(out.channels, ref["channels"], atol=atol, rtol=0)
    torch.testing.assert_close(out.alpha, ref["alpha"], atol=atol, rtol=0)
    torch.testing.assert_close(out.depth, ref["depth"], atol=atol, rtol=0)
    for k, i in enumerate(proj.ids.tolist()):
        m2, cov, z = ref["projected"][i]
        torch.testing.assert_close(proj.means2d[k], m2, atol=1e-9, rtol=1e-9)
        torch.testing.assert_close(proj.conics[k], torch.linalg.inv(cov)[[0, 0, 1], [0, 1, 1]],
                                   atol=1e-9, rtol=1e-7)
        torch.testing.assert_close(proj.depths[k], z)
    return proj, out, ref


SCENES = {
    "random_30": dict(seed=0, n=30, size=(24, 16), n_ch=3),
    "random_200_rotated_cam": dict(seed=1, n=200, size=(40, 32), n_ch=5,
                                   cam=dict(viewmat=_look_viewmat(0.3, -0.2, (0.4, -0.3, -0.5)),
                                            fx=34.0, fy=29.0, cx=19.3, cy=17.1)),
    "random_80_one_channel": dict(seed=2, n=80, size=(32, 24), n_ch=1),
}


@pytest.mark.parametrize("name", list(SCENES))
def test_forward_matches_reference(name):
    cfg = SCENES[name]
    w, h = cfg["size"]
    cam = _camera(w, h, **cfg.get("cam", {}))
    scene = _random_scene(cfg["seed"], cfg["n"], cfg["n_ch"])
    bg = torch.linspace(-0.5, 0.5, cfg["n_ch"], dtype=F64)
    proj, out, _ = _assert_matches_reference(scene, cam, background=bg)
    assert out.channels.shape == (h, w, cfg["n_ch"])
    assert out.depth.shape == out.alpha.shape == (h, w)
    assert 0.1 < float(out.alpha.mean()) <= 1.0  # the scene actually covers the image


def test_early_stop_on_dense_opaque_scene():
    check_early_stop(_assert_matches_reference, _camera(40, 32), scale=(0.15, 0.4), opacity=(0.85, 1.0), atol=1e-5)


def test_culling_behind_outside_and_beyond_far():
    scene = culling_scene([  # rows 0-5: tests/rasterizers/scenes.py CULLING_MEANS
        [1.7, 0.0, 3.0],     # 6 centre off-image, 3-sigma box still overlaps the image
        [3.5, 0.0, 3.0],     # 7 just off the right edge with its whole footprint
        [0.2, 0.1, 0.0],     # 8 exactly on the camera plane
    ])
    proj, out, ref = _assert_matches_reference(scene, _camera(32, 24))
    assert proj.ids.tolist() == [0, 6]
    assert torch.isfinite(out.channels).all() and torch.isfinite(out.depth).all()


def test_single_gaussian_closed_form():
    s, z, f, o = 0.1, 2.0, 40.0, 0.8
    cam = _camera(21, 21, fx=f, cx=10.5, cy=10.5)  # optical axis through pixel (10, 10)'s centre
    means = torch.tensor([[0.0, 0.0, z]], dtype=F64)
    quats = torch.tensor([[0.3, -0.2, 0.5, 0.1]], dtype=F64)  # isotropic: rotation irrelevant
    scales = torch.full((1, 3), s, dtype=F64)
    opac = torch.tensor([o], dtype=F64)
    proj, out = _render(TorchRasterizer(), (means, quats, scales, opac, torch.ones(1, 2,
                                                                               dtype=F64)), cam)
    var = (f * s / z) ** 2 + 0.3
    torch.testing.assert_close(proj.conics[0], torch.tensor([1 / var, 0.0, 1 / var], dtype=F64))
    assert proj.radii.tolist() == [[math.ceil(3 * math.sqrt(var))] * 2]
    assert proj.radii.dtype == torch.int32
    assert math.isclose(float(out.alpha[10, 10]), o, rel_tol=1e-12)
    for dx, dy in [(3, 0), (0, -2), (2, 2), (6, 1)]:  # (6, 1): d2 = 37 / 4.3 = 8.6 <= 9
        expected = o * math.exp(-0.5 * (dx * dx + dy * dy) / var)
        assert math.isclose(float(out.alpha[10 + dy, 10 + dx]), expected, rel_tol=1e-12)
    # (6, 2): d2 = 40 / 4.3 = 9.3 > 9 while o * exp(-d2 / 2) = 0.0076 >= 1/255, so only the
    # 3-sigma rule removes it
    assert float(out.alpha[10 + 2, 10 + 6]) == 0.0
    covered = out.alpha > 0
    torch.testing.assert_close(out.depth[covered], torch.full_like(out.depth[covered], z))
    torch.testing.assert_close(out.channels[..., 0], out.alpha)


def _gradcheck_scene():
    """4 Gaussians on a 10x8 image with every pixel/Gaussian pair away from thresholds."""
    cam = _camera(10, 8, fx=12.0)
    for seed in range(100):
        scene = _random_scene(seed, 4, 2, spread=(0.5, 0.4, 0.3), scale=(0.15, 0.35),
                              opacity=(0.3, 0.8))
        ref = render_reference(*scene, cam)
        d2, alphas = ref["d2"], ref["alphas"]
        if len(ref["ids"]) < 4:
            continue
        # finite differences (eps 1e-6) move d2 and alpha by ~1e-5 relative: far from these
        thresholds_ok = ((d2 - 9.0).abs().min() > 0.02
                         and ((alphas - 1 / 255).abs() / alphas.clamp_min(1e-12)).min() > 0.01)
        if thresholds_ok:
            return scene, cam
    raise AssertionError("no threshold-free gradcheck scene found")


@pytest.mark.parametrize("which", ["means", "quats", "scales", "opacities", "channels",
                                   "background"])
def test_gradcheck(which):
    scene, cam = _gradcheck_scene()
    names = ["means", "quats", "scales", "opacities", "channels"]
    inputs = dict(zip(names, scene))
    inputs["background"] = torch.tensor([0.3, -0.7], dtype=F64)
    # tiny chunks (chunk seams) for the cheap inputs; default chunks where gradcheck is slow
    rast = TorchRasterizer(chunk_size=13 if which in ("opacities", "channels") else 1 << 20)

    def fn(x):
        args = dict(inputs, **{which: x})
        proj = rast.project(args["means"], args["quats"], args["scales"], args["opacities"], cam)
        out = rast.render(proj, args["channels"][proj.ids], args["background"])
        return out.channels, out.depth, out.alpha

    x = inputs[which].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(fn, (x,), eps=1e-6, atol=1e-6, rtol=1e-4)


def test_gradients_match_reference_autograd():
    scene = _random_scene(5, 40, 3, opacity=(0.3, 0.95))
    cam = _camera(24, 16, fx=20.0)
    bg = torch.tensor([0.2, 0.1, -0.3], dtype=F64)
    weights = torch.randn(16, 24, 3, dtype=F64, generator=torch.Generator().manual_seed(1))

    def grads(render_fn):
        leaves = [t.clone().requires_grad_(True) for t in scene] + [bg.clone().requires_grad_(True)]
        ch, depth, alpha = render_fn(leaves)
        ((ch * weights).sum() + depth.sum() * 0.1 + alpha.sum()).backward()
        return [t.grad for t in leaves]

    rast = TorchRasterizer()

    def ours(leaves):
        m, q, s, o, c, b = leaves
        proj = rast.project(m, q, s, o, cam)
        out = rast.render(proj, c[proj.ids], b)
        return out.channels, out.depth, out.alpha

    def reference(leaves):
        ref = render_reference(*leaves[:5], cam, leaves[5])
        return ref["channels"], ref["depth"], ref["alpha"]

    for g_ours, g_ref in zip(grads(ours), grads(reference)):
        torch.testing.assert_close(g_ours, g_ref, atol=1e-8, rtol=1e-6)


def test_analytic_backward_matches_autograd_path():
    scene = _random_scene(10, 150, 7, opacity=(0.4, 1.0), scale=(0.05, 0.3))
    cam = _camera(32, 24)
    grads = []
    for analytic in (True, False):
        leaves = [t.clone().requires_grad_(True) for t in scene]
        rast = TorchRasterizer(analytic_backward=analytic, chunk_size=300)
        proj = rast.project(*leaves[:4], cam)
        proj.means2d.retain_grad()
        out = rast.render(proj, leaves[4][proj.ids], torch.ones(7, dtype=F64))
        (out.channels.square().sum() + out.depth.sum() + 3 * out.alpha.sum()).backward()
        grads.append([t.grad for t in leaves] + [proj.means2d.grad])
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-8)


def test_chunk_size_does_not_change_result():
    scene = _random_scene(6, 120, 6, opacity=(0.5, 1.0))
    cam = _camera(16, 12, fx=15.0)
    results = []
    for chunk in (1, 40, 1 << 22):  # 1: every pixel / every Gaussian box its own chunk
        leaves = [t.clone().requires_grad_(True) for t in scene]
        rast = TorchRasterizer(chunk_size=chunk)
        proj = rast.project(*leaves[:4], cam)
        out = rast.render(proj, leaves[4][proj.ids])
        (out.channels.sum() + out.depth.sum() + out.alpha.sum()).backward()
        results.append([out.channels, out.depth, out.alpha] + [t.grad for t in leaves])
    for other in results[1:]:
        for a, b in zip(results[0], other):
            torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-12)


def test_projection_is_reused_across_renders():
    scene = _random_scene(7, 60, 3)
    cam = _camera(24, 16)
    rast = TorchRasterizer()
    means = scene[0].clone().requires_grad_(True)
    proj = rast.project(means, *scene[1:4], cam)
    proj.means2d.retain_grad()
    rgb = rast.render(proj, scene[4][proj.ids])
    frags = rast.fragments(proj)
    feats = torch.randn(proj.num_visible, 48, dtype=F64, requires_grad=True)
    sem = rast.render(proj, feats)
    assert rast.fragments(proj) is frags  # one fragment build for both renders
    assert sem.channels.shape == (16, 24, 48)
    torch.testing.assert_close(sem.alpha, rgb.alpha)
    (rgb.channels.sum() + sem.channels.square().sum()).backward()
    assert proj.means2d.grad.shape == (proj.num_visible, 2)
    assert means.grad is not None and feats.grad is not None
    ref = render_reference(scene[0], *scene[1:4], torch.zeros(60, 48, dtype=F64).index_copy(
        0, proj.ids, feats.detach()), cam)
    torch.testing.assert_close(sem.channels, ref["channels"], atol=1e-9, rtol=0)


def test_shared_weights_give_the_sum_of_separate_gradients():
    scene = _random_scene(11, 80, 3, opacity=(0.3, 1.0))
    cam = _camera(24, 16)
    feats = torch.randn(80, 8, dtype=F64, generator=torch.Generator().manual_seed(2))
    rast = TorchRasterizer()

    def leaves():
        return [t.clone().requires_grad_(True) for t in scene[:4]]

    def loss(out, k):
        return (out.channels.sin() * (k + 1)).sum() + out.depth.sum() * k

    shared = leaves()
    proj = rast.project(*shared, cam)
    with torch.no_grad():  # a no-grad render first must not poison the grad-mode cache
        rast.render(proj, scene[4][proj.ids])
    total = loss(rast.render(proj, scene[4][proj.ids]), 0) + loss(
        rast.render(proj, feats[proj.ids]), 1)
    total.backward()
    separate = [torch.zeros_like(t) for t in scene[:4]]
    for k, ch in enumerate((scene[4], feats)):
        ls = leaves()
        p = rast.project(*ls, cam)
        loss(rast.render(p, ch[p.ids]), k).backward()
        for acc, t in zip(separate, ls):
            acc += t.grad
    for a, b in zip(shared, separate):
        torch.testing.assert_close(a.grad, b, atol=1e-10, rtol=1e-8)


def test_float32_close_to_float64():
    scene = _random_scene(8, 100, 3, opacity=(0.3, 1.0))
    cam = _camera(32, 24)
    _, out64 = _render(TorchRasterizer(), scene, cam)
    _, out32 = _render(TorchRasterizer(), [t.float() for t in scene], _camera(32, 24,
                                                                              dtype=torch.float32))
    assert out32.channels.dtype == torch.float32
    torch.testing.assert_close(out32.channels.double(), out64.channels, atol=1e-4, rtol=0)
    torch.testing.assert_close(out32.alpha.double(), out64.alpha, atol=1e-5, rtol=0)


def test_nothing_visible_gives_background_and_zero_grads():
    means = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, -3.0]], dtype=F64, requires_grad=True)
    quats = torch.tensor([[1.0, 0, 0, 0]] * 2, dtype=F64)
    scales = torch.full((2, 3), 0.1, dtype=F64)
    opac = torch.full((2,), 0.5, dtype=F64)
    bg = torch.tensor([0.1, 0.2, 0.3], dtype=F64, requires_grad=True)
    rast = TorchRasterizer()
    proj = rast.project(means, quats, scales, opac, _camera(8, 6))
    assert proj.num_visible == 0 and proj.radii.shape == (0, 2)
    out = rast.render(proj, torch.zeros(0, 3, dtype=F64), bg)
    torch.testing.assert_close(out.channels, bg.expand(6, 8, 3))
    assert float(out.alpha.detach().abs().max()) == 0.0
    assert float(out.depth.detach().abs().max()) == 0.0
    out.channels.sum().backward()
    torch.testing.assert_close(bg.grad, torch.full((3,), 48.0, dtype=F64))


def test_protocol_and_gsplat_without_cuda():
    rast = TorchRasterizer(chunk_size=1000)
    assert isinstance(rast, Rasterizer) and rast.chunk_size == 1000
    assert rast.primitives == frozenset({"3dgs"})
    if not torch.cuda.is_available():
        from psplat.rasterizers import GsplatRasterizer

        with pytest.raises(RuntimeError, match="rasterizer=torch"):
            GsplatRasterizer()


def test_render_rejects_misaligned_channels():
    scene = _random_scene(9, 20, 3)
    scene[0][0] = torch.tensor([0.0, 0.0, -2.0], dtype=F64)  # behind the camera: M < N
    rast = TorchRasterizer()
    proj = rast.project(*scene[:4], _camera(16, 12))
    with pytest.raises(ValueError):
        rast.render(proj, scene[4])  # all N instead of the M visible
