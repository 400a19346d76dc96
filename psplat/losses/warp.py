"""Label warping loss (PanopticSplatting, "Label Warping Loss").

Each pixel r_m of frame m is unprojected with its depth, moved into an adjacent training frame
n and projected there; the rendered semantic distribution of m at r_m is pulled towards the
one of n at r_{m->n}:

    p_m       = D(r_m) K_m^-1 [u, v, 1]^T
    p_{m->n}  = T_n T_m^-1 p_m            (T = world-to-camera = inverse(c2w))
    r_{m->n}  = project(K_n, p_{m->n})
    L_warp    = mean over valid r_m of || sem_m(r_m) - sem_n(r_{m->n}) ||

Conventions (same as `psplat.core.cameras`): OpenCV camera (x right, y down, z forward); pixel
(i, j) has its centre at u = j + 0.5, v = i + 0.5, and K maps camera points to those
coordinates, so the image covers u in [0, W], v in [0, H].

Choices the paper leaves open, fixed here:
  * "Inside the image" means the image rectangle u in [0, W], v in [0, H]; sampling uses
    `padding_mode="border"` so the outer half-pixel ring (between the boundary and the
    outermost pixel centres) takes the edge pixel's value instead of fading towards zero.
  * The whole warp (depth, intrinsics, poses) is a constant: the loss is meant to make the
    semantics multi-view consistent, not to move geometry to where the labels happen to agree.
  * Optional occlusion test (not in the paper): depth_n is sampled with *nearest* lookup
    because bilinear lookup across an occlusion edge invents depths belonging to neither
    surface; a pixel is dropped when |z_{m->n} - depth_n| > occlusion_tol * z_{m->n}
    (relative, so one tolerance works near and far). Where depth_n itself is invalid (<= 0 or
    non-finite) there is no evidence of occlusion and the pixel is kept.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

_DISTANCES = ("l1", "l2")


def _pixel_centres(h: int, w: int, device, dtype) -> tuple[Tensor, Tensor]:
    """Pixel-centre coordinates u [H, W] (column + 0.5) and v [H, W] (row + 0.5)."""
    v, u = torch.meshgrid(torch.arange(h, device=device, dtype=dtype) + 0.5,
                          torch.arange(w, device=device, dtype=dtype) + 0.5, indexing="ij")
    return u, v


def _warp_points(depth_m: Tensor, K_m: Tensor, c2w_m: Tensor, K_n: Tensor,
                 c2w_n: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """depth_m [H, W] -> (u_n [H, W], v_n [H, W], z_n [H, W]): m's pixels seen from n.

    Done in float64 because the relative pose and K^-1 compound rounding; a 1e-4 px error
    would already break the exact-identity guarantee the tests rely on.
    """
    h, w = depth_m.shape
    f64 = torch.float64
    u, v = _pixel_centres(h, w, depth_m.device, f64)
    pix = torch.stack([u, v, torch.ones_like(u)], dim=-1)  # [H, W, 3]
    rays = pix @ torch.linalg.inv(K_m.to(f64)).T  # [H, W, 3], z = 1
    p_m = rays * depth_m.to(f64)[..., None]
    # T_n T_m^-1 = inverse(c2w_n) @ c2w_m: m camera -> world -> n camera.
    rel = torch.linalg.inv(c2w_n.to(f64)) @ c2w_m.to(f64)
    p_n = p_m @ rel[:3, :3].T + rel[:3, 3]
    z = p_n[..., 2]
    # Guard the division only; points with z <= 0 are masked by the caller.
    z_safe = torch.where(z > 0, z, torch.ones_like(z))
    proj = (p_n / z_safe[..., None]) @ K_n.to(f64).T
    return proj[..., 0], proj[..., 1], z


def _to_grid(u: Tensor, v: Tensor, w: int, h: int) -> Tensor:
    """Pixel coordinates [H, W] -> grid_sample grid [1, H, W, 2] for align_corners=False.

    With align_corners=False, -1 and +1 are the outer edges of the image, i.e. u = 0 and
    u = W; hence g = 2u / W - 1, which puts pixel j's centre (u = j + 0.5) exactly on the
    location grid_sample uses for pixel j.
    """
    return torch.stack([2.0 * u / w - 1.0, 2.0 * v / h - 1.0], dim=-1)[None]


def _sample(img: Tensor, grid: Tensor, mode: str) -> Tensor:
    """img [H', W', C], grid [1, H, W, 2] -> [H, W, C]."""
    out = F.grid_sample(img.permute(2, 0, 1)[None], grid, mode=mode,
                        padding_mode="border", align_corners=False)
    return out[0].permute(1, 2, 0)


def _occlusion_ok(depth_n: Tensor, grid: Tensor, z: Tensor, tol: float) -> Tensor:
    """[H, W] bool: projected depth z agrees with n's depth map (see module docstring)."""
    d_n = _sample(depth_n.detach().to(grid.dtype)[..., None], grid, "nearest")[..., 0]
    known = torch.isfinite(d_n) & (d_n > 0)
    return ~known | ((z - d_n).abs() <= tol * z)


def _distance(a: Tensor, b: Tensor, distance: str) -> Tensor:
    """a, b [..., C] -> [...]: L1 (sum of |.| over classes) or Euclidean distance."""
    diff = a - b
    if distance == "l1":
        return diff.abs().sum(dim=-1)
    # vector_norm's backward is 0 (not NaN) at a zero difference, so l2 is safe on agreement.
    return torch.linalg.vector_norm(diff, dim=-1)


def warp_loss(sem_m: Tensor, depth_m: Tensor, K_m: Tensor, c2w_m: Tensor,
              sem_n: Tensor, K_n: Tensor, c2w_n: Tensor,
              depth_n: Tensor | None = None, occlusion_tol: float | None = 0.05,
              valid_m: Tensor | None = None, distance: str = "l1") -> tuple[Tensor, dict]:
    """Label warping loss of frame m against one neighbour frame n.

    sem_m [H, W, C], depth_m [H, W] (metres; <= 0 or non-finite = no depth), K_m [3, 3],
    c2w_m [4, 4]; sem_n [H', W', C], K_n [3, 3], c2w_n [4, 4]; depth_n [H', W'] optional
    (enables the occlusion test unless occlusion_tol is None); valid_m [H, W] bool optional.
    Returns (loss [], {"valid_fraction": float, "valid": [H, W] bool}).
    Gradients reach sem_m and sem_n; all geometry is treated as constant.
    """
    if distance not in _DISTANCES:
        raise ValueError(f"distance must be one of {_DISTANCES}, got {distance!r}")
    if sem_m.shape[-1] != sem_n.shape[-1]:
        raise ValueError(f"class counts differ: {sem_m.shape[-1]} vs {sem_n.shape[-1]}")
    h, w = depth_m.shape
    hn, wn = sem_n.shape[:2]
    depth_m = depth_m.detach()
    with torch.no_grad():
        u_n, v_n, z = _warp_points(depth_m, K_m.detach(), c2w_m.detach(), K_n.detach(),
                                   c2w_n.detach())
        valid = torch.isfinite(depth_m) & (depth_m > 0) & (z > 0)
        valid &= (u_n >= 0) & (u_n <= wn) & (v_n >= 0) & (v_n <= hn)
        if valid_m is not None:
            valid &= valid_m.to(torch.bool)
        # Park invalid pixels on a harmless in-image location: huge or non-finite grid values
        # would otherwise reach grid_sample (and its backward) for pixels we throw away.
        u_n = torch.where(valid, u_n, torch.full_like(u_n, 0.5))
        v_n = torch.where(valid, v_n, torch.full_like(v_n, 0.5))
        grid = _to_grid(u_n, v_n, wn, hn).to(sem_n.dtype)
        if depth_n is not None and occlusion_tol is not None:
            valid &= _occlusion_ok(depth_n, grid, z.to(sem_n.dtype), occlusion_tol)
    n_valid = int(valid.sum())
    info = {"valid_fraction": n_valid / float(h * w), "valid": valid}
    if n_valid == 0:
        # Differentiable zero so a step whose neighbour sees nothing still back-propagates.
        return (sem_m.sum() + sem_n.sum()) * 0.0, info
    warped = _sample(sem_n, grid, "bilinear")  # [H, W, C]
    loss = _distance(sem_m[valid], warped[valid], distance).mean()
    return loss, info


def neighbour_frames(train_ids: list[int], position: int, offsets: list[int]) -> list[int]:
    """Training frames at list positions position + o (o in offsets) that exist, in offset order.

    E.g. offsets [-1, 1] gives the adjacent training frames; the first/last frame gets one.
    """
    if not 0 <= position < len(train_ids):
        raise IndexError(f"position {position} outside train_ids of length {len(train_ids)}")
    return [train_ids[position + o] for o in offsets if 0 <= position + o < len(train_ids)]
