"""Torch2DGSRasterizer against the brute-force float64 reference (reference_2dgs.py), closed
forms, gradcheck and self-consistency."""

from __future__ import annotations

import functools
import math

import pytest
import torch

from psplat.bases.surfel import surface_losses
from psplat.core.cameras import Camera
from psplat.core.geometry import depth_to_normals
from psplat.rasterizers import Rasterizer
from psplat.rasterizers.torch_2dgs import RenderOutput2D, Torch2DGSRasterizer, normals_to_world
from tests.rasterizers.reference_2dgs import render_reference_2dgs, rotation_columns
from tests.rasterizers.scenes import check_early_stop, culling_scene, random_scene
from tests.rasterizers.scenes import look_viewmat as _look_viewmat
from tests.rasterizers.scenes import render as _render

F64 = torch.float64
OUTPUTS = ("channels", "depth", "alpha", "normals", "distortion")
# disks a little larger than the 3DGS tests' ellipsoids by default
_random_scene = functools.partial(random_scene, scale=(0.05, 0.3))


def _camera(width: int, height: int, *, fx: float = 30.0, fy: float | None = None,
            cx: float | None = None, cy: float | None = None, skew: float = 0.0,
            viewmat: torch.Tensor | None = None) -> Camera:
    fy = fx if fy is None else fy
    cx = width / 2 if cx is None else cx
    cy = height / 2 if cy is None else cy
    K = torch.tensor([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=F64)
    return Camera(torch.eye(4, dtype=F64) if viewmat is None else viewmat, K, width, height)


def _assert_matches_reference(scene, cam, background=None, depth_mode="surface", atol=1e-6,
                              **rast_kwargs):
    proj, out = _render(Torch2DGSRasterizer(depth_mode=depth_mode, **rast_kwargs), scene, cam,
                        background)
    ref = render_reference_2dgs(*scene, cam, background, depth_mode=depth_mode)
    assert isinstance(out, RenderOutput2D)
    assert proj.ids.tolist() == ref["ids"]
    for key in OUTPUTS:
        torch.testing.assert_close(getattr(out, key), ref[key], atol=atol, rtol=0, msg=key)
    for k, i in enumerate(proj.ids.tolist()):
        torch.testing.assert_close(proj.means2d[k], ref["means2d"][i], atol=1e-9, rtol=1e-9)
        torch.testing.assert_close(proj.depths[k], ref["centre_depth"][i])
    # radii bound every pixel a disk contributes to
    used = ref["tables"]["used"]
    h, w = cam.height, cam.width
    ys, xs = torch.meshgrid(torch.arange(h, dtype=F64) + 0.5, torch.arange(w, dtype=F64) + 0.5,
                            indexing="ij")
    pix = torch.stack([xs, ys], -1).reshape(-1, 2)
    row_of = {i: k for k, i in enumerate(proj.ids.tolist())}
    for d, i in enumerate(ref["order"]):
        k = row_of[i]
        hit = pix[used[d]]
        if hit.numel():
            off = (hit - proj.means2d[k].detach()).abs().amax(0)
            assert bool((off <= proj.radii[k].to(F64)).all()), (i, off, proj.radii[k])
    return proj, out, ref


SCENES = {
    "random_100": dict(seed=0, n=100, size=(32, 24), n_ch=3, cam=dict(cx=16.3, cy=11.8, fy=28.0)),
    "random_150_rotated_skewed_cam": dict(
        seed=1, n=150, size=(32, 24), n_ch=5,
        cam=dict(viewmat=_look_viewmat(0.3, -0.2, (0.4, -0.3, -0.5)), fx=34.0, fy=29.0,
                 cx=15.3, cy=13.1, skew=1.5)),
    "random_120_one_channel_small_disks": dict(seed=2, n=120, size=(30, 20), n_ch=1,
                                               scale=(0.01, 0.08), min_alpha=0.05),
}


@pytest.mark.parametrize("name", list(SCENES))
def test_forward_matches_reference(name):
    cfg = SCENES[name]
    w, h = cfg["size"]
    cam = _camera(w, h, **cfg.get("cam", {}))
    scene = _random_scene(cfg["seed"], cfg["n"], cfg["n_ch"], scale=cfg.get("scale", (0.05, 0.3)))
    bg = torch.linspace(-0.5, 0.5, cfg["n_ch"], dtype=F64)
    _, out, ref = _assert_matches_reference(scene, cam, background=bg)
    assert out.channels.shape == (h, w, cfg["n_ch"])
    assert out.depth.shape == out.alpha.shape == out.distortion.shape == (h, w)
    assert out.normals.shape == (h, w, 3)
    # the scene actually covers the image
    assert cfg.get("min_alpha", 0.1) < float(out.alpha.mean()) <= 1.0
    assert float(out.distortion.max()) > 1e-3  # overlapping disks: distortion exercised
    # both kernels were exercised
    lowpass = ref["tables"]["lowpass"][ref["tables"]["used"]]
    assert 0 < int(lowpass.sum()) < lowpass.numel()


def test_center_depth_mode_matches_reference():
    cfg = SCENES["random_100"]
    cam = _camera(*cfg["size"], **cfg["cam"])
    scene = _random_scene(cfg["seed"], cfg["n"], cfg["n_ch"])
    _, out_c, _ = _assert_matches_reference(scene, cam, depth_mode="center")
    _, out_s = _render(Torch2DGSRasterizer(), scene, cam)
    # only depth and distortion depend on the mode
    for key in ("channels", "alpha", "normals"):
        torch.testing.assert_close(getattr(out_c, key), getattr(out_s, key), atol=0, rtol=0)
    assert float((out_c.depth - out_s.depth).abs().max()) > 1e-3


def test_early_stop_on_dense_opaque_scene():
    check_early_stop(_assert_matches_reference, _camera(32, 24), scale=(0.2, 0.5), opacity=(0.9, 1.0))


def test_culling_behind_outside_and_crossing_camera_plane():
    scene = culling_scene([  # rows 0-5: tests/rasterizers/scenes.py CULLING_MEANS
        [1.9, 0.0, 3.0],     # 6 centre off-image, footprint still overlaps the image
        [3.5, 0.0, 3.0],     # 7 off the right edge with its whole footprint
        [0.1, 0.05, 0.3],    # 8 tilted, 3-sigma extent reaches behind the camera
    ])
    scene[1][8] = torch.tensor([0.7, 0.6, 0.2, 0.1], dtype=F64)  # quats
    proj, out, ref = _assert_matches_reference(scene, _camera(32, 24))
    assert proj.ids.tolist() == [0, 6, 8]
    assert proj.radii.dtype == torch.int32 and proj.radii.shape == (3, 2)
    assert not hasattr(proj, "conics")  # no EWA payload on a 2DGS projection
    assert torch.isfinite(out.channels).all() and torch.isfinite(out.depth).all()
    # disk 8 contributes, but only where its surface is beyond the near plane
    assert bool(ref["tables"]["used"][ref["order"].index(8)].any())


def _single_disk(quat, scale_uv, mean, opacity=0.8, cam=None, depth_mode="surface"):
    cam = cam or _camera(21, 21, fx=40.0, cx=10.5, cy=10.5)  # axis through pixel (10, 10)
    means = torch.tensor([mean], dtype=F64)
    quats = torch.tensor([quat], dtype=F64)
    scales = torch.tensor([[scale_uv[0], scale_uv[1], 0.3]], dtype=F64)
    opac = torch.tensor([opacity], dtype=F64)
    colors = torch.ones(1, 2, dtype=F64)
    return cam, _render(Torch2DGSRasterizer(depth_mode=depth_mode),
                        (means, quats, scales, opac, colors), cam)


def _offsets(n: int = 21, centre: int = 10):
    d = torch.arange(n, dtype=F64) - centre
    return d[None, :].expand(n, n), d[:, None].expand(n, n)  # dx, dy [H, W]


def test_fronto_parallel_disk_closed_form():
    z, f, o, phi = 2.0, 40.0, 0.8, 0.7
    s_u, s_v = 0.1, 0.14  # f s / z = 2 and 2.8 px: the disk kernel wins off-centre
    quat = [math.cos(phi / 2), 0.0, 0.0, math.sin(phi / 2)]  # in-plane rotation by phi
    cam, (proj, out) = _single_disk(quat, (s_u, s_v), [0.0, 0.0, z], o)
    dx, dy = _offsets()
    u = (math.cos(phi) * dx + math.sin(phi) * dy) * z / (f * s_u)
    v = (-math.sin(phi) * dx + math.cos(phi) * dy) * z / (f * s_v)
    s3 = u * u + v * v
    expected = torch.where(s3 <= 9.0, o * torch.exp(-0.5 * s3), torch.zeros_like(s3))
    torch.testing.assert_close(out.alpha, expected, atol=1e-12, rtol=1e-12)
    assert int((out.alpha > 0).sum()) > 60
    covered = out.alpha > 0
    torch.testing.assert_close(out.depth[covered], torch.full_like(out.depth[covered], z),
                               atol=1e-12, rtol=0)
    # the normal (0, 0, 1) is flipped to face the camera
    torch.testing.assert_close(out.normals, out.alpha[..., None] * torch.tensor([0.0, 0, -1],
                                                                             dtype=F64))
    assert float(out.distortion.abs().max()) == 0.0
    torch.testing.assert_close(proj.means2d[0], torch.tensor([10.5, 10.5], dtype=F64))
    # 3-sigma box of the rotated ellipse with pixel sigmas 2 and 2.8
    c, s = math.cos(phi), math.sin(phi)
    assert proj.radii[0].tolist() == [math.ceil(3 * math.hypot(2.0 * c, 2.8 * s)),
                                      math.ceil(3 * math.hypot(2.0 * s, 2.8 * c))]


def test_small_disk_is_the_lowpass_gaussian():
    z, o = 2.0, 0.8
    _, (_, out) = _single_disk([1.0, 0.0, 0.0, 0.0], (0.01, 0.01), [0.0, 0.0, z], o)  # 0.2 px
    dx, dy = _offsets()
    r2 = dx * dx + dy * dy
    # s2 = 2 |d|^2 <= 9 <=> |d|^2 <= 4.5: 13 pixels, alpha = o exp(-|d|^2)
    expected = torch.where(r2 <= 4.5, o * torch.exp(-r2), torch.zeros_like(r2))
    torch.testing.assert_close(out.alpha, expected, atol=1e-12, rtol=1e-12)
    assert int((out.alpha > 0).sum()) == 13
    covered = out.alpha > 0
    torch.testing.assert_close(out.depth[covered], torch.full_like(out.depth[covered], z))


def test_edge_on_disk_stays_visible_through_the_lowpass():
    # n = (1, 0, 0) with the camera in the disk's plane: no ray meets the disk away from the
    # camera centre (and pixel column 10 is parallel to the plane: n.r = 0 exactly)
    z, o = 2.0, 0.6
    _, (_, out) = _single_disk([0.5, 0.5, 0.5, 0.5], (0.2, 0.2), [0.0, 0.0, z], o)
    dx, dy = _offsets()
    r2 = dx * dx + dy * dy
    expected = torch.where(r2 <= 4.5, o * torch.exp(-r2), torch.zeros_like(r2))
    torch.testing.assert_close(out.alpha, expected, atol=1e-12, rtol=1e-12)
    covered = out.alpha > 0
    torch.testing.assert_close(out.depth[covered], torch.full_like(out.depth[covered], z))
    assert torch.isfinite(out.normals).all()


@pytest.mark.parametrize("depth_mode", ["surface", "center"])
def test_tilted_disk_depth_lies_on_its_plane(depth_mode):
    viewmat = _look_viewmat(0.2, 0.1, (0.3, -0.2, -0.4))
    cam = _camera(32, 24, fx=30.0, cx=15.7, cy=12.2, viewmat=viewmat)
    quat = torch.tensor([0.9, 0.3, -0.25, 0.1], dtype=F64)
    mean = [0.2, -0.1, 2.2]
    _, (proj, out) = _single_disk(quat.tolist(), (0.5, 0.35), mean, 0.9, cam=cam,
                                  depth_mode=depth_mode)
    rot = rotation_columns(quat)
    view = viewmat
    p = view[:3, :3] @ torch.tensor(mean, dtype=F64) + view[:3, 3]
    n_cam = view[:3, :3] @ rot[:, 2]
    h, w = cam.height, cam.width
    ys, xs = torch.meshgrid(torch.arange(h, dtype=F64) + 0.5, torch.arange(w, dtype=F64) + 0.5,
                            indexing="ij")
    rays = torch.stack([xs, ys, torch.ones_like(xs)], -1) @ torch.linalg.inv(cam.K).T
    z_plane = (n_cam @ p) / (rays @ n_cam)
    covered = out.alpha > 0
    assert int(covered.sum()) > 150
    if depth_mode == "surface":
        torch.testing.assert_close(out.depth[covered], z_plane[covered], atol=1e-10, rtol=0)
        # back-projected depth is on the plane n.X = n.p
        points = out.depth[..., None] * rays
        torch.testing.assert_close((points @ n_cam)[covered],
                                   torch.full_like(z_plane[covered], float(n_cam @ p)),
                                   atol=1e-10, rtol=0)
    else:
        torch.testing.assert_close(out.depth[covered],
                                   torch.full_like(z_plane[covered], float(p[2])))
    # camera-frame normal, flipped to face the camera
    facing = n_cam * (1.0 if float(n_cam @ p) < 0 else -1.0)
    torch.testing.assert_close(out.normals[covered] / out.alpha[covered][:, None],
                               facing.expand(int(covered.sum()), 3))
    torch.testing.assert_close(proj.normals[0], facing)
    world = normals_to_world(proj.normals, cam)[0]  # the world-frame disk normal, facing
    torch.testing.assert_close(world, rot[:, 2] * (1.0 if float(n_cam @ p) < 0 else -1.0))
    # depth_to_normals (the one depth-normal construction, used by the bases' normal term)
    # recovers the camera-frame plane normal from the depth map alone (it works in float32)
    if depth_mode == "surface":
        from_depth = depth_to_normals(z_plane, cam.K).to(F64)
        interior = from_depth.abs().sum(-1) > 0
        assert int(interior.sum()) == (h - 2) * (w - 2)
        torch.testing.assert_close(from_depth[interior],
                                   facing.expand(int(interior.sum()), 3),
                                   atol=1e-5, rtol=0)


def test_surface_normal_term_is_zero_on_a_plane_and_differentiable():
    viewmat = _look_viewmat(0.1, -0.15, (0.1, 0.0, -0.3))
    cam = _camera(24, 18, fx=25.0, viewmat=viewmat)
    quat = torch.tensor([[0.95, 0.2, -0.15, 0.05]], dtype=F64, requires_grad=True)
    means = torch.tensor([[0.1, 0.0, 2.0]], dtype=F64, requires_grad=True)
    scales = torch.tensor([[8.0, 8.0, 1.0]], dtype=F64)  # covers the whole image
    opac = torch.tensor([0.95], dtype=F64)
    rast = Torch2DGSRasterizer()
    proj = rast.project(means, quat, scales, opac, cam)
    out = rast.render(proj, torch.ones(1, 1, dtype=F64))
    assert bool((out.alpha > 0.5).all())
    n_cam = out.normals  # camera frame already
    # the bases' normal term (psplat/bases/surfel.py surface_losses), fed by this rasterizer
    loss = surface_losses(out.depth, out.alpha, n_cam, out.depth.detach(), cam.K)["normal"]
    assert abs(float(loss.detach())) < 1e-5  # depth_to_normals works in float32
    # misaligned rendered normals give a positive error
    tilted = torch.nn.functional.normalize(n_cam + torch.tensor([0.3, 0.0, 0.0], dtype=F64), dim=-1)
    assert float(surface_losses(out.depth, out.alpha, tilted * out.alpha[..., None],
                                out.depth.detach(), cam.K)["normal"].detach()) > 1e-3
    (loss + out.depth.mean()).backward()
    assert torch.isfinite(quat.grad).all() and torch.isfinite(means.grad).all()


# ------------------------------------------------------------------------------ gradients

def _gradcheck_scene():
    scene = list(_random_scene(11, 6, 2, centre=(0.0, 0.0, 2.5), spread=(0.35, 0.3, 0.3),
                               scale=(0.12, 0.3), opacity=(0.3, 0.9)))
    # one tiny disk whose pixels are all low-pass
    scene[2][5, :2] = torch.tensor([0.012, 0.009], dtype=F64)
    return tuple(scene), _camera(12, 10, fx=14.0, cx=6.2, cy=4.9)


def _assert_margins(ref, cam, margin=1e-4):
    """No pixel near a discrete switch, so finite differences see a smooth function."""
    t = ref["tables"]
    s = torch.minimum(t["s3"], t["s2"])
    near_footprint = s <= 9.0 + 1.0
    assert float((s - 9.0).abs().min()) > margin
    assert float((t["alpha_raw"] - 1.0 / 255.0).abs().min()) > margin * 0.01
    assert float((t["alpha_raw"] - 0.999).abs().min()) > margin
    assert float((t["s3"] - t["s2"])[near_footprint].abs().min()) > margin
    assert float((t["surface_depth"] - cam.near)[near_footprint].abs().min()) > margin
    assert float(ref["transmittance"].min()) > 1e-3  # far from the early stop
    used = t["used"]
    z = t["surface_depth"]
    for p in range(used.shape[1]):
        zs = torch.sort(z[used[:, p], p]).values
        if zs.numel() > 1:
            assert float(zs.diff().min()) > margin  # |z_i - z_j| away from its kink


def _loss_fn(rast, cam, weights):
    def fn(means, quats, scales, opac, colors, bg):
        proj = rast.project(means, quats, scales, opac, cam)
        out = rast.render(proj, colors[proj.ids], bg)
        return torch.stack([(getattr(out, k) * weights[k]).sum() for k in OUTPUTS])
    return fn


@pytest.mark.parametrize("analytic", [True, False])
@pytest.mark.parametrize("depth_mode", ["surface", "center"])
def test_gradcheck_all_inputs(analytic, depth_mode):
    scene, cam = _gradcheck_scene()
    bg = torch.tensor([0.3, -0.2], dtype=F64)
    ref = render_reference_2dgs(*scene, cam, bg, depth_mode=depth_mode)
    assert len(ref["ids"]) == 6
    assert bool(ref["tables"]["lowpass"][ref["tables"]["used"]].any())
    assert float(ref["distortion"].max()) > 1e-3
    _assert_margins(ref, cam)
    gen = torch.Generator().manual_seed(3)
    weights = {k: torch.randn(ref[k].shape, generator=gen, dtype=F64) for k in OUTPUTS}
    rast = Torch2DGSRasterizer(depth_mode=depth_mode, analytic_backward=analytic)
    inputs = tuple(t.clone().requires_grad_(True) for t in (*scene, bg))
    assert torch.autograd.gradcheck(_loss_fn(rast, cam, weights), inputs, eps=1e-6,
                                    atol=1e-6, rtol=1e-5)


def _grads(rast_or_ref, scene, cam, bg, weights, depth_mode="surface"):
    """-> grads of (means, quats, scales, opacities, colors, background), outputs, and the
    Projection (None for the reference)."""
    leaves = [t.clone().requires_grad_(True) for t in (*scene, bg)]
    proj = None
    if rast_or_ref == "reference":
        ref = render_reference_2dgs(*leaves[:5], cam, leaves[5], depth_mode=depth_mode)
        outs = {k: ref[k] for k in OUTPUTS}
    else:
        proj = rast_or_ref.project(*leaves[:4], cam)
        proj.means2d.retain_grad()
        out = rast_or_ref.render(proj, leaves[4][proj.ids], leaves[5])
        outs = {k: getattr(out, k) for k in OUTPUTS}
    sum((outs[k] * weights[k]).sum() for k in OUTPUTS).backward()
    return [t.grad for t in leaves], outs, proj


def test_gradients_match_reference_autograd_and_chunking():
    # larger scene than gradcheck allows: analytic backward vs autograd through the
    # independent reference, and invariance to chunk_size (many tiny chunks)
    cfg = SCENES["random_100"]
    cam = _camera(*cfg["size"], **cfg["cam"])
    scene = _random_scene(cfg["seed"], 60, 3)
    bg = torch.tensor([0.1, 0.2, 0.3], dtype=F64)
    gen = torch.Generator().manual_seed(4)
    weights = {k: torch.randn((cam.height, cam.width) + ((3,) if k in ("channels", "normals")
                                                         else ()), generator=gen, dtype=F64)
               for k in OUTPUTS}
    g_ref, o_ref, _ = _grads("reference", scene, cam, bg, weights)
    g_ours, o_ours, _ = _grads(Torch2DGSRasterizer(), scene, cam, bg, weights)
    g_chunk, o_chunk, _ = _grads(Torch2DGSRasterizer(chunk_size=37), scene, cam, bg, weights)
    for a, b, c in zip(g_ours, g_ref, g_chunk):
        assert float((a - b).norm() / b.norm()) < 1e-9
        torch.testing.assert_close(c, a, atol=1e-10, rtol=1e-10)
    for k in OUTPUTS:
        torch.testing.assert_close(o_chunk[k], o_ours[k], atol=1e-10, rtol=0)


def test_means2d_grad_is_the_screen_space_gradient():
    # identity camera, no skew: the loss depends on mean x only through means2d x (at fixed
    # depth), so d/dmean_x = fx / z * d/dmeans2d_x -- gsplat's "gradient_2dgs" signal
    scene = _random_scene(5, 20, 2, scale=(0.1, 0.3))
    cam = _camera(32, 24, fx=30.0, fy=27.0, cx=16.2, cy=12.3)
    weights = {k: torch.randn((24, 32) + ((2,) if k == "channels" else (3,) if k == "normals"
                                          else ()), generator=torch.Generator().manual_seed(6),
                              dtype=F64) for k in OUTPUTS}
    grads, _, proj = _grads(Torch2DGSRasterizer(), scene, cam, torch.zeros(2, dtype=F64), weights)
    g2d = proj.means2d.grad
    z = proj.depths.detach()
    assert float(g2d.abs().max()) > 1e-3
    torch.testing.assert_close(grads[0][proj.ids, 0], g2d[:, 0] * 30.0 / z, atol=1e-10, rtol=1e-8)
    torch.testing.assert_close(grads[0][proj.ids, 1], g2d[:, 1] * 27.0 / z, atol=1e-10, rtol=1e-8)


# -------------------------------------------------------------------------------- misc

def test_float32_close_to_float64():
    cfg = SCENES["random_100"]
    cam64 = _camera(*cfg["size"], **cfg["cam"])
    scene = _random_scene(cfg["seed"], cfg["n"], cfg["n_ch"])
    _, out64 = _render(Torch2DGSRasterizer(), scene, cam64)
    cam32 = Camera(cam64.viewmat.float(), cam64.K.float(), cam64.width, cam64.height)
    _, out32 = _render(Torch2DGSRasterizer(), tuple(t.float() for t in scene), cam32)
    for k in OUTPUTS:
        torch.testing.assert_close(getattr(out32, k).double(), getattr(out64, k), atol=2e-4,
                                   rtol=0, msg=k)


def test_all_culled_renders_background_and_backpropagates():
    scene = _random_scene(7, 10, 3, centre=(0.0, 0.0, -3.0))  # all behind the camera
    leaves = [t.clone().requires_grad_(True) for t in scene]
    rast = Torch2DGSRasterizer()
    cam = _camera(8, 6)
    proj = rast.project(*leaves[:4], cam)
    assert proj.num_visible == 0
    bg = torch.tensor([0.2, 0.4, 0.6], dtype=F64)
    out = rast.render(proj, leaves[4][proj.ids], bg)
    torch.testing.assert_close(out.channels, bg.expand(6, 8, 3))
    assert float(out.alpha.detach().abs().max()) == 0.0
    assert float(out.distortion.detach().abs().max()) == 0.0
    (out.channels.sum() + out.depth.sum()).backward()
    assert float(leaves[4].grad.abs().max()) == 0.0


def test_interface():
    rast = Torch2DGSRasterizer()
    assert isinstance(rast, Rasterizer)
    assert rast.primitives == frozenset({"2dgs"})
    with pytest.raises(ValueError):
        Torch2DGSRasterizer(depth_mode="ndc")
    scene = _random_scene(8, 5, 2)
    proj, out = _render(rast, scene, _camera(8, 6))
    with pytest.raises(ValueError):
        rast.render(proj, torch.zeros(proj.num_visible + 1, 2, dtype=F64))
