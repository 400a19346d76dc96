"""Brute-force float64 2DGS reference, written independently of psplat.rasterizers.

Every disk is intersected with every pixel's ray directly in camera space (t = n.p / n.r,
X = t r, u = t_u.(X - p) / s_u, ...), composited one disk at a time in centre-depth order,
vectorised over pixels only; the depth distortion is the explicit double sum.  Slow by design:
it is the specification (see psplat/rasterizers/torch_2dgs.py for the rules).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from psplat.core.cameras import Camera

ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.999
T_MIN = 1e-4
LOWPASS_SIGMA = math.sqrt(2.0) / 2.0  # pixels


def _hamilton(a: Tensor, b: Tensor) -> Tensor:
    """Quaternion product a b, wxyz [4]."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz,
                        aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw])


def rotation_columns(q: Tensor) -> Tensor:
    """q [4] wxyz -> [3, 3] whose columns are the rotated basis vectors (q e_k q*)."""
    q = q / q.norm()
    conj = q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)
    cols = []
    for k in range(3):
        e = torch.zeros(4, dtype=q.dtype)
        e[k + 1] = 1.0
        cols.append(_hamilton(_hamilton(q, e), conj)[1:])
    return torch.stack(cols, dim=1)


def _disk(mean, quat, scale, cam: Camera):
    """-> camera-space centre p, axes t_u, t_v, n [3] each, scales (s_u, s_v), world R."""
    view = cam.viewmat.double()
    rot = rotation_columns(quat)
    p = view[:3, :3] @ mean + view[:3, 3]
    axes = view[:3, :3] @ rot
    return p, axes[:, 0], axes[:, 1], axes[:, 2], scale[0], scale[1], rot


def _project(point: Tensor, cam: Camera) -> Tensor:
    K = cam.K.double()
    h = K @ point
    return h[:2] / h[2]


def unit_circle(n_samples: int = 2048) -> tuple[Tensor, Tensor]:
    theta = torch.arange(n_samples, dtype=torch.float64) * (2.0 * math.pi / n_samples)
    return torch.cos(theta), torch.sin(theta)


def footprint_box(p, tu, tv, su, sv, cam: Camera, circle: tuple[Tensor, Tensor]):
    """Pixel box of the 3-sigma disk boundary (sampled at the unit_circle() points) united
    with the low-pass 3-sigma circle; None if the disk reaches z <= 0 (unbounded)."""
    cos, sin = circle
    # boundary points, one coordinate at a time (small elementwise ops only)
    X, Y, Z = (p[k] + 3.0 * (cos * (su * tu[k]) + sin * (sv * tv[k])) for k in range(3))
    if float(Z.min()) <= 0.0:
        return None
    K = cam.K.double()
    x = (K[0, 0] * X + K[0, 1] * Y) / Z + K[0, 2]
    y = K[1, 1] * Y / Z + K[1, 2]
    c = _project(p, cam)
    r = 3.0 * LOWPASS_SIGMA
    return (min(float(x.min()), float(c[0]) - r), max(float(x.max()), float(c[0]) + r),
            min(float(y.min()), float(c[1]) - r), max(float(y.max()), float(c[1]) + r))


def is_visible(p, tu, tv, su, sv, cam: Camera, circle: tuple[Tensor, Tensor]) -> bool:
    if not (cam.near < float(p[2].detach()) < cam.far):
        return False
    box = footprint_box(p.detach(), tu.detach(), tv.detach(), float(su.detach()),
                        float(sv.detach()), cam,
                        circle)
    if box is None:
        return True
    x0, x1, y0, y1 = box
    return x1 > 0 and x0 < cam.width and y1 > 0 and y0 < cam.height


def _kernel(p, tu, tv, n, su, sv, rays, pix, cam: Camera, detached_lowpass=None):
    """Per pixel: s3, s2, low-pass flag, intersection depth t.  Differentiable where it is
    used: the branch not taken is evaluated on a dummy denominator (never inf)."""
    denom = rays @ n  # n.r
    lowpass = detached_lowpass
    if lowpass is None:
        with torch.no_grad():
            t = (n @ p) / denom
            X = t[:, None] * rays
            u = (X - p) @ tu / su
            v = (X - p) @ tv / sv
            s3 = torch.where(denom != 0, u * u + v * v, torch.full_like(u, math.inf))
            c = _project(p, cam)
            s2 = ((pix - c) ** 2).sum(-1) / LOWPASS_SIGMA ** 2
            lowpass = s2 < s3
    safe = torch.where(lowpass | (denom == 0), torch.ones_like(denom), denom)
    t = (n @ p) / safe
    X = t[:, None] * rays
    u = (X - p) @ tu / su
    v = (X - p) @ tv / sv
    c = _project(p, cam)
    s2 = ((pix - c) ** 2).sum(-1) / LOWPASS_SIGMA ** 2
    return u * u + v * v, s2, lowpass, t


def render_reference_2dgs(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor,
                          colors: Tensor, cam: Camera, background: Tensor | None = None,
                          depth_mode: str = "surface") -> dict:
    """All inputs float64; colors [N, C] for all N disks.  Returns ids (visible, ascending),
    channels [H, W, C], depth, alpha [H, W], normals [H, W, 3] (camera frame), distortion [H, W],
    and per-(disk, pixel) tables for margin checks.  Differentiable by autograd."""
    h, w_ = cam.height, cam.width
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64),
                            torch.arange(w_, dtype=torch.float64), indexing="ij")
    pix = torch.stack([xs + 0.5, ys + 0.5], -1).reshape(-1, 2)  # [P, 2]
    K = cam.K.double()
    fx, fy, cx, cy, skew = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    ry = (pix[:, 1] - cy) / fy
    rx = (pix[:, 0] - cx - skew * ry) / fx
    rays = torch.stack([rx, ry, torch.ones_like(rx)], -1)  # [P, 3], r_z = 1
    n_pix, n_ch = pix.shape[0], colors.shape[1]

    disks = []
    circle = unit_circle()
    for i in range(means.shape[0]):
        p, tu, tv, n, su, sv, rot = _disk(means[i], quats[i], scales[i], cam)
        if is_visible(p, tu, tv, su, sv, cam, circle):
            disks.append((float(p[2].detach()), i, p, tu, tv, n, su, sv, rot))
    ids = sorted(d[1] for d in disks)
    disks.sort(key=lambda d: (d[0], d[1]))

    color = torch.zeros(n_pix, n_ch, dtype=torch.float64)
    alpha_acc = torch.zeros(n_pix, dtype=torch.float64)
    normal_acc = torch.zeros(n_pix, 3, dtype=torch.float64)
    trans = torch.ones(n_pix, dtype=torch.float64)
    done = torch.zeros(n_pix, dtype=torch.bool)
    weights, depths = [], []
    tables = {k: [] for k in ("s3", "s2", "alpha_raw", "surface_depth", "lowpass", "used")}
    for _, i, p, tu, tv, n, su, sv, rot in disks:
        s3, s2, lowpass, t = _kernel(p, tu, tv, n, su, sv, rays, pix, cam)
        s = torch.where(lowpass, s2, s3)
        a = torch.clamp(opacities[i] * torch.exp(-0.5 * s), max=ALPHA_MAX)
        surface = torch.where(lowpass, p[2].expand_as(t), t)
        z = p[2].expand_as(t) if depth_mode == "center" else surface
        hit = ((s.detach() <= 9.0) & (a.detach() >= ALPHA_MIN)
               & (surface.detach() >= cam.near) & ~done)
        next_t = trans * (1.0 - a)
        stop = hit & (next_t.detach() <= T_MIN)
        done = done | stop
        use = hit & ~stop
        wgt = torch.where(use, a * trans, torch.zeros_like(a))
        # gsplat's dual-visible rule: the normal faces the camera
        facing = 1.0 if float(-(n @ p).detach()) > 0 else -1.0
        color = color + wgt[:, None] * colors[i]
        alpha_acc = alpha_acc + wgt
        normal_acc = normal_acc + wgt[:, None] * (facing * n)  # camera frame
        trans = torch.where(use, next_t, trans)
        weights.append(wgt)
        depths.append(torch.where(use, z, torch.zeros_like(z)))
        for k, val in (("s3", s3), ("s2", s2), ("alpha_raw", opacities[i] * torch.exp(-0.5 * s)),
                       ("surface_depth", surface), ("lowpass", lowpass), ("used", use)):
            tables[k].append(val.detach())
    depth_num = torch.zeros(n_pix, dtype=torch.float64)
    distortion = torch.zeros(n_pix, dtype=torch.float64)
    if weights:
        W = torch.stack(weights)  # [D, P]
        Z = torch.stack(depths)
        depth_num = (W * Z).sum(0)
        live = W.detach().abs().sum(1) > 0
        W, Z = W[live], Z[live]
        parts = []
        for p0 in range(0, n_pix, 64):  # the explicit double sum over ordered pairs (i, j)
            w, z = W[:, p0:p0 + 64], Z[:, p0:p0 + 64]
            parts.append((w[:, None] * w[None, :] * (z[:, None] - z[None, :]).abs()).sum((0, 1)))
        distortion = torch.cat(parts)
    if background is not None:
        color = color + (1.0 - alpha_acc)[:, None] * background
    return {
        "ids": ids,
        "order": [d[1] for d in disks],
        "channels": color.reshape(h, w_, n_ch),
        "depth": (depth_num / alpha_acc.clamp_min(1e-10)).reshape(h, w_),
        "alpha": alpha_acc.reshape(h, w_),
        "normals": normal_acc.reshape(h, w_, 3),
        "distortion": distortion.reshape(h, w_),
        "transmittance": trans.reshape(h, w_),
        "stopped": done.reshape(h, w_),
        "means2d": {d[1]: _project(d[2], cam) for d in disks},
        "centre_depth": {d[1]: d[2][2] for d in disks},
        "tables": {k: (torch.stack(v) if v else torch.zeros(0, n_pix)) for k, v in tables.items()},
    }
