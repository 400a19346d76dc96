"""Brute-force float64 reference renderer, written independently of psplat.rasterizers.

Every pixel is tested against every Gaussian; Gaussians are then composited one at a time in
depth order, vectorised over pixels only.  Slow by design: it is the specification.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from psplat.core.cameras import Camera

EPS2D = 0.3
ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.999
T_MIN = 1e-4


def rotation_from_quat(q: Tensor) -> Tensor:
    """q [4] wxyz -> [3, 3], by rotating the basis vectors with q v q*."""
    q = q / q.norm()
    w, v = q[0], q[1:]

    def rotate(p: Tensor) -> Tensor:
        # Rodrigues form of q p q*: p + 2w (v x p) + 2 v x (v x p)
        t = 2.0 * torch.linalg.cross(v, p)
        return p + w * t + torch.linalg.cross(v, t)

    eye = torch.eye(3, dtype=q.dtype)
    return torch.stack([rotate(eye[i]) for i in range(3)], dim=1)


def project_one(mean: Tensor, quat: Tensor, scale: Tensor, cam: Camera):
    """-> (mean2d [2], cov2d [2, 2], depth) for one Gaussian."""
    viewmat = cam.viewmat.double()
    p = viewmat[:3, :3] @ mean + viewmat[:3, 3]
    rot = rotation_from_quat(quat)
    cov_world = rot @ torch.diag(scale ** 2) @ rot.T
    cov_cam = viewmat[:3, :3] @ cov_world @ viewmat[:3, :3].T
    K = cam.K.double()
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x, y, z = p[0], p[1], p[2]
    # Jacobian at the mean, with x/z and y/z limited to 1.3x the half-FoV span as in gsplat.
    half_x, half_y = 0.5 * cam.width / fx, 0.5 * cam.height / fy
    u = torch.clamp(x / z, -(cx / fx + 0.3 * half_x), (cam.width - cx) / fx + 0.3 * half_x)
    v = torch.clamp(y / z, -(cy / fy + 0.3 * half_y), (cam.height - cy) / fy + 0.3 * half_y)
    zero = torch.zeros((), dtype=p.dtype)
    jac = torch.stack([torch.stack([fx / z, zero, -fx * u / z]),
                       torch.stack([zero, fy / z, -fy * v / z])])
    cov2d = jac @ cov_cam @ jac.T + EPS2D * torch.eye(2, dtype=p.dtype)
    mean2d = torch.stack([fx * x / z + cx, fy * y / z + cy])
    return mean2d, cov2d, z


def is_visible(mean2d: Tensor, cov2d: Tensor, z: Tensor, cam: Camera) -> bool:
    if not (cam.near < float(z) < cam.far):
        return False
    if float(torch.linalg.det(cov2d)) <= 0:
        return False
    rx = math.ceil(3.0 * math.sqrt(float(cov2d[0, 0])))
    ry = math.ceil(3.0 * math.sqrt(float(cov2d[1, 1])))
    x, y = float(mean2d[0]), float(mean2d[1])
    return x + rx > 0 and x - rx < cam.width and y + ry > 0 and y - ry < cam.height


def render_reference(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor,
                     colors: Tensor, cam: Camera, background: Tensor | None = None) -> dict:
    """colors [N, C] (for all N inputs).  Returns ids (visible, sorted), channels [H, W, C],
    depth [H, W], alpha [H, W], and the per-pixel d2 / alpha tables for margin checks.
    Differentiable by autograd (thresholds are decided on detached values)."""
    ys, xs = torch.meshgrid(torch.arange(cam.height, dtype=torch.float64),
                            torch.arange(cam.width, dtype=torch.float64), indexing="ij")
    pix = torch.stack([xs + 0.5, ys + 0.5], dim=-1).reshape(-1, 2)  # [P, 2]
    n_pix, n_ch = pix.shape[0], colors.shape[1]

    projected = []
    for i in range(means.shape[0]):
        m2, cov, z = project_one(means[i], quats[i], scales[i], cam)
        if is_visible(m2.detach(), cov.detach(), z.detach(), cam):
            projected.append((float(z.detach()), i, m2, cov, z))
    ids = sorted(i for _, i, *_ in projected)
    proj_by_id = {i: (m2, cov, z) for _, i, m2, cov, z in projected}
    projected.sort(key=lambda t: (t[0], t[1]))

    color = torch.zeros(n_pix, n_ch, dtype=torch.float64)
    depth_num = torch.zeros(n_pix, dtype=torch.float64)
    alpha_acc = torch.zeros(n_pix, dtype=torch.float64)
    trans = torch.ones(n_pix, dtype=torch.float64)
    done = torch.zeros(n_pix, dtype=torch.bool)
    d2_table, alpha_table = [], []
    for _, i, m2, cov, z in projected:
        delta = pix - m2
        d2 = (delta @ torch.linalg.inv(cov) * delta).sum(-1)
        a = torch.clamp(opacities[i] * torch.exp(-0.5 * d2), max=ALPHA_MAX)
        d2_table.append(d2.detach())
        alpha_table.append(a.detach())
        hit = (d2.detach() <= 9.0) & (a.detach() >= ALPHA_MIN) & ~done
        next_t = trans * (1.0 - a)
        stop = hit & (next_t.detach() <= T_MIN)
        done = done | stop
        use = hit & ~stop
        w = torch.where(use, a * trans, torch.zeros_like(a))
        color = color + w[:, None] * colors[i]
        depth_num = depth_num + w * z
        alpha_acc = alpha_acc + w
        trans = torch.where(use, next_t, trans)
    if background is not None:
        color = color + (1.0 - alpha_acc)[:, None] * background
    h, w_ = cam.height, cam.width
    return {
        "ids": ids,
        "projected": proj_by_id,  # id -> (mean2d [2], cov2d [2, 2], depth)
        "channels": color.reshape(h, w_, n_ch),
        "depth": (depth_num / alpha_acc.clamp_min(1e-10)).reshape(h, w_),
        "alpha": alpha_acc.reshape(h, w_),
        "transmittance": trans.reshape(h, w_),
        "stopped": done.reshape(h, w_),  # pixels where the early stop cut a Gaussian off
        "d2": torch.stack(d2_table) if d2_table else torch.zeros(0, n_pix),
        "alphas": torch.stack(alpha_table) if alpha_table else torch.zeros(0, n_pix),
    }
