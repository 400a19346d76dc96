"""Gsplat2DGSRasterizer against Torch2DGSRasterizer(depth_mode="center").

* CUDA tests (skipped without a device): gsplat's real 2DGS kernels in float32 against the
  float64 torch backend.
* A CPU test of the backend's own glue code (packing, output reshapes, camera-frame normals,
  background, depth channel, the means2d gradient tap): the four gsplat calls are replaced by a
  float64 emulation -- the projection is gsplat's own pure-torch ``_fully_fused_projection_2dgs``,
  the compositor follows ``RasterizeToPixels2DGSFwd.cu`` line by line (tile culling included).

Scenes where the two backends' rules coincide: opacity <= 0.35 (alpha >= 1/255 then implies
min(s3, s2) <= 9), disks within ~40 degrees of facing the camera and >= ~1 px per sigma (the
low-pass never wins, so gsplat's low-pass centre -- its box centre, not the projected centre --
never matters), everything in front of the near plane.
"""

from __future__ import annotations

import math

import pytest
import torch

from psplat.core.cameras import Camera
from psplat.rasterizers.torch_2dgs import Torch2DGSRasterizer
from tests.rasterizers.reference_2dgs import render_reference_2dgs

F64 = torch.float64
OUTPUTS = ("channels", "depth", "alpha", "normals", "distortion")
cuda_only = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


def _facing_scene(seed: int, n: int, n_ch: int, opacity=(0.05, 0.35), scale=(0.12, 0.27)):
    gen = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=gen, dtype=F64) * torch.tensor([1.0, 0.8, 0.5],
                                                                      dtype=F64)
    means = means + torch.tensor([0.0, 0.0, 4.0], dtype=F64)
    # small rotations (normal near +z), half of them turned over (normal near -z)
    quats = torch.cat([torch.ones(n, 1, dtype=F64),
                       0.15 * torch.randn(n, 3, generator=gen, dtype=F64)], dim=1)
    flip = torch.rand(n, generator=gen) < 0.5
    quats[flip] = torch.stack([-quats[flip, 1], quats[flip, 0], -quats[flip, 3],
                               quats[flip, 2]], dim=1)  # (0, 1, 0, 0) * q: 180 deg about x
    scales = scale[0] + (scale[1] - scale[0]) * torch.rand(n, 3, generator=gen, dtype=F64)
    opac = opacity[0] + (opacity[1] - opacity[0]) * torch.rand(n, generator=gen, dtype=F64)
    colors = torch.randn(n, n_ch, generator=gen, dtype=F64)
    return means, quats, scales, opac, colors


def _random_scene(seed: int, n: int, n_ch: int):
    gen = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=gen, dtype=F64) * torch.tensor([1.2, 0.9, 0.7],
                                                                      dtype=F64)
    means = means + torch.tensor([0.0, 0.0, 4.0], dtype=F64)
    quats = torch.randn(n, 4, generator=gen, dtype=F64)
    scales = 0.02 + 0.2 * torch.rand(n, 3, generator=gen, dtype=F64)
    opac = 0.5 + 0.5 * torch.rand(n, generator=gen, dtype=F64)
    colors = torch.randn(n, n_ch, generator=gen, dtype=F64)
    return means, quats, scales, opac, colors


def _camera(width: int, height: int) -> Camera:
    K = torch.tensor([[0.9 * width, 0.0, width / 2 + 0.3], [0.0, 0.9 * width, height / 2 - 0.2],
                      [0.0, 0.0, 1.0]], dtype=F64)
    c, s = math.cos(0.1), math.sin(0.1)  # turned a little about y, so world != camera frame
    c2w = torch.eye(4, dtype=F64)
    c2w[:3, :3] = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=F64)
    c2w[:3, 3] = torch.tensor([0.1, -0.05, -0.2], dtype=F64)
    return Camera.from_c2w(c2w, K, width, height)


def _run(rast, scene, cam, device, dtype, weights):
    leaves = [t.to(device, dtype).requires_grad_(True) for t in scene]
    bg = torch.linspace(0.0, 1.0, scene[4].shape[1], dtype=F64).to(device, dtype)
    bg.requires_grad_(True)
    cam_d = Camera(cam.viewmat.to(device, dtype), cam.K.to(device, dtype), cam.width,
                   cam.height)
    proj = rast.project(*leaves[:4], cam_d)
    proj.means2d.retain_grad()
    out = rast.render(proj, leaves[4][proj.ids], bg)
    loss = sum((getattr(out, k) * weights[k].to(device, dtype)).sum() for k in OUTPUTS)
    loss.backward()
    res = {k: getattr(out, k).detach().double().cpu() for k in OUTPUTS}
    res["grads"] = [t.grad.double().cpu() for t in leaves + [bg]]
    res["ids"] = proj.ids.cpu()
    res["means2d"] = proj.means2d.detach().double().cpu()
    res["means2d_grad"] = proj.means2d.grad.double().cpu()
    return res


def _weights(cam: Camera, n_ch: int, seed: int = 1):
    gen = torch.Generator().manual_seed(seed)
    shapes = {"channels": (n_ch,), "normals": (3,), "depth": (), "alpha": (), "distortion": ()}
    return {k: torch.randn((cam.height, cam.width) + s, generator=gen, dtype=F64)
            for k, s in shapes.items()}


def _compare(ours, theirs, atol, grad_rtol, depth_atol, m2d_atol):
    for k in ("channels", "alpha", "normals"):
        torch.testing.assert_close(theirs[k], ours[k], atol=atol, rtol=0, msg=k)
    solid = ours["alpha"] > 0.05  # expected depth is ill-conditioned where alpha ~ 0
    torch.testing.assert_close(theirs["depth"][solid], ours["depth"][solid], atol=depth_atol,
                               rtol=0, msg="depth")
    torch.testing.assert_close(theirs["distortion"], ours["distortion"], atol=depth_atol,
                               rtol=0, msg="distortion")
    for name, g_theirs, g_ours in zip(("means", "quats", "scales", "opacities", "colors",
                                       "background"), theirs["grads"], ours["grads"]):
        err = (g_theirs - g_ours).norm() / g_ours.norm().clamp_min(1e-12)
        assert err < grad_rtol, (name, float(err))
    # means2d and its (screen-space) gradient, on the disks both backends see
    pos_theirs = {int(i): k for k, i in enumerate(theirs["ids"])}
    pairs = [(k, pos_theirs[int(i)]) for k, i in enumerate(ours["ids"]) if int(i) in pos_theirs]
    assert len(pairs) >= 0.9 * len(ours["ids"])
    i_ours, i_theirs = (torch.tensor(p) for p in zip(*pairs))
    torch.testing.assert_close(theirs["means2d"][i_theirs], ours["means2d"][i_ours],
                               atol=m2d_atol, rtol=0)
    g_o, g_t = ours["means2d_grad"][i_ours], theirs["means2d_grad"][i_theirs]
    assert float(g_o.norm()) > 0
    assert float((g_t - g_o).norm() / g_o.norm()) < grad_rtol


# ------------------------------------------------------------------- real gsplat kernels

@cuda_only
@pytest.mark.cuda
@pytest.mark.parametrize("n_ch", [3, 48])
def test_parity_exact_rules(n_ch):
    from psplat.rasterizers.gsplat_2dgs_backend import Gsplat2DGSRasterizer

    scene = _facing_scene(0, 300, n_ch)
    cam = _camera(64, 48)
    weights = _weights(cam, n_ch)
    ours = _run(Torch2DGSRasterizer(depth_mode="center"), scene, cam, "cpu", F64, weights)
    theirs = _run(Gsplat2DGSRasterizer(), scene, cam, "cuda", torch.float32, weights)
    _compare(ours, theirs, atol=2e-4, grad_rtol=5e-3, depth_atol=5e-3, m2d_atol=0.3)


@cuda_only
@pytest.mark.cuda
def test_parity_opaque_random_orientations_within_tolerance():
    # random orientations (low-pass active, gsplat's box-centre low-pass), opaque (gsplat
    # also blends beyond 3 sigma): only close, not equal
    from psplat.rasterizers.gsplat_2dgs_backend import Gsplat2DGSRasterizer

    scene = _random_scene(2, 400, 3)
    cam = _camera(64, 48)
    weights = _weights(cam, 3)
    ours = _run(Torch2DGSRasterizer(depth_mode="center"), scene, cam, "cpu", F64, weights)
    theirs = _run(Gsplat2DGSRasterizer(), scene, cam, "cuda", torch.float32, weights)
    assert (theirs["alpha"] - ours["alpha"]).abs().max() < 0.1
    assert (theirs["alpha"] - ours["alpha"]).abs().mean() < 5e-3
    assert (theirs["channels"] - ours["channels"]).abs().mean() < 1e-2


# ------------------------------------------------- glue code on emulated gsplat kernels

def _fake_projection(means, quats, scales, viewmats, Ks, width, height, eps2d=0.3,
                     near_plane=0.01, far_plane=1e10, radius_clip=0.0, packed=False,
                     sparse_grad=False):
    from gsplat.cuda._torch_impl_2dgs import _fully_fused_projection_2dgs

    assert packed
    radii, means2d, depths, ray_transforms, normals = _fully_fused_projection_2dgs(
        means, quats, scales, viewmats, Ks, width, height, near_plane, far_plane)
    # the torch impl scales its normals by scales[:, 2]; the CUDA kernel's are unit
    normals = torch.nn.functional.normalize(normals, dim=-1)
    gid = torch.nonzero((radii[0] > 0).all(-1)).squeeze(1)
    zeros = torch.zeros_like(gid, dtype=torch.int32)
    return (zeros, zeros, gid.int(), radii[0][gid], means2d[0][gid], depths[0][gid],
            ray_transforms[0][gid], normals[0][gid])


def _fake_isect_tiles(means2d, radii, depths, tile_size, tile_width, tile_height, sort=True,
                      segmented=False, packed=False, n_images=None, image_ids=None,
                      gaussian_ids=None):
    """Per packed disk: its tile range as in IntersectTile.cu, carried to the fake
    compositor in flatten_ids (the backend passes it through untouched), depth sorted."""
    order = torch.argsort(depths, stable=True)
    tx, ty = means2d[:, 0] / tile_size, means2d[:, 1] / tile_size
    rx, ry = radii[:, 0].to(means2d) / tile_size, radii[:, 1].to(means2d) / tile_size
    ranges = torch.stack([torch.floor(tx - rx).clamp(0, tile_width),
                          torch.floor(ty - ry).clamp(0, tile_height),
                          torch.ceil(tx + rx).clamp(0, tile_width),
                          torch.ceil(ty + ry).clamp(0, tile_height)], -1).long()
    return None, None, torch.cat([order[:, None], ranges[order]], dim=1)


def _fake_offset_encode(isect_ids, n_images, tile_width, tile_height):
    return torch.zeros(n_images, tile_height, tile_width, dtype=torch.int32)


def _fake_rasterize(means2d, ray_transforms, colors, opacities, normals, densify, image_width,
                    image_height, tile_size, isect_offsets, flatten_ids, backgrounds=None,
                    masks=None, packed=False, absgrad=False, distloss=False):
    """RasterizeToPixels2DGSFwd.cu in float64 torch, vectorised over pixels (autograd)."""
    assert packed and backgrounds is None
    ys, xs = torch.meshgrid(torch.arange(image_height), torch.arange(image_width),
                            indexing="ij")
    px, py = xs.reshape(-1).to(means2d) + 0.5, ys.reshape(-1).to(means2d) + 0.5
    tile_x, tile_y = xs.reshape(-1) // tile_size, ys.reshape(-1) // tile_size
    n_pix = px.shape[0]
    out = colors.new_zeros(n_pix, colors.shape[1])
    normal_out = colors.new_zeros(n_pix, 3)
    trans = colors.new_ones(n_pix)
    distort = colors.new_zeros(n_pix)
    accum_vis_depth = colors.new_zeros(n_pix)
    done = torch.zeros(n_pix, dtype=torch.bool)
    for g, x0, y0, x1, y1 in flatten_ids.tolist():
        in_tile = (tile_x >= x0) & (tile_x < x1) & (tile_y >= y0) & (tile_y < y1)
        m = ray_transforms[g]
        h_u = px[:, None] * m[2] - m[0]
        h_v = py[:, None] * m[2] - m[1]
        cross = torch.linalg.cross(h_u, h_v)
        ok = cross[:, 2].detach() != 0
        cz = torch.where(ok, cross[:, 2], 1.0)
        s = cross[:, :2] / cz[:, None]
        w3 = (s * s).sum(-1)
        d = means2d[g] - torch.stack([px, py], -1)
        w2 = 2.0 * (d * d).sum(-1)
        sigma = 0.5 * torch.minimum(w3, w2)
        alpha = torch.clamp(opacities[g] * torch.exp(-sigma), max=0.999)
        hit = in_tile & ok & (sigma.detach() >= 0) & (alpha.detach() >= 1.0 / 255.0) & ~done
        next_t = trans * (1.0 - alpha)
        stop = hit & (next_t.detach() <= 1e-4)
        done = done | stop
        use = hit & ~stop
        vis = torch.where(use, alpha * trans, 0.0)
        out = out + vis[:, None] * colors[g]
        normal_out = normal_out + vis[:, None] * normals[g]
        depth = colors[g, -1]
        distort = distort + 2.0 * (vis * depth * (1.0 - trans) - vis * accum_vis_depth)
        accum_vis_depth = accum_vis_depth + vis * depth
        trans = torch.where(use, next_t, trans)
    shape = (1, image_height, image_width)
    return (out.reshape(*shape, -1), (1.0 - trans).reshape(*shape, 1),
            normal_out.reshape(*shape, 3), distort.reshape(*shape, 1),
            torch.zeros(*shape, 1, dtype=colors.dtype))


def test_backend_glue_on_emulated_gsplat_kernels(monkeypatch):
    import gsplat.cuda._wrapper as wrapper

    from psplat.rasterizers.gsplat_2dgs_backend import Gsplat2DGSRasterizer

    for name, fake in (("fully_fused_projection_2dgs", _fake_projection),
                       ("isect_tiles", _fake_isect_tiles),
                       ("isect_offset_encode", _fake_offset_encode),
                       ("rasterize_to_pixels_2dgs", _fake_rasterize)):
        monkeypatch.setattr(wrapper, name, fake)
    with monkeypatch.context() as m:
        m.setattr(torch.cuda, "is_available", lambda: True)
        rast = Gsplat2DGSRasterizer()
    scene = _facing_scene(0, 120, 3, scale=(0.22, 0.45))  # >= ~1.2 px per sigma at f = 29
    cam = _camera(32, 24)
    ref = render_reference_2dgs(*scene, cam, depth_mode="center")
    assert not bool((ref["tables"]["lowpass"] & ref["tables"]["used"]).any())
    weights = _weights(cam, 3)
    ours = _run(Torch2DGSRasterizer(depth_mode="center"), scene, cam, "cpu", F64, weights)
    theirs = _run(rast, scene, cam, "cpu", F64, weights)
    assert float(ours["alpha"].mean()) > 0.15
    # the same rules in float64: equal up to rounding; means2d differ by gsplat's box centre
    _compare(ours, theirs, atol=1e-9, grad_rtol=1e-8, depth_atol=1e-8, m2d_atol=0.3)
