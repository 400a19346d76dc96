"""RGB-D geometry: back-projection to world points (Gaussian initialisation) and depth normals.

Conventions match `psplat.core.cameras.Camera`: OpenCV camera (x right, y down, z forward), pixel
(row v, column u) has its centre at continuous coordinates (u + 0.5, v + 0.5), depth is the
camera-space z (not the ray length), poses are camera-to-world.
"""

from __future__ import annotations

from typing import Protocol, Sequence

import torch
from torch import Tensor


class FramesWithDepth(Protocol):
    """What back-projection reads of a scene (psplat.data.SceneData has it; core imports no data)."""

    images: object  # [F, H, W, 3] float in [0, 1] when indexed
    depths: object  # [F, H, W] metres, 0 = invalid
    c2w: Tensor  # [F, 4, 4]
    K: Tensor  # [F, 3, 3]
    height: int
    width: int


def pixel_rays(height: int, width: int, K: Tensor, stride: int = 1) -> Tensor:
    """-> [h, w, 3] camera-space directions with z = 1 for pixel centres (every stride-th pixel).

    Multiplying by the z-depth gives the camera-space point.
    """
    K = K.to(torch.float32)
    v = torch.arange(0, height, stride, dtype=torch.float32) + 0.5
    u = torch.arange(0, width, stride, dtype=torch.float32) + 0.5
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    x = (uu - K[0, 2] - K[0, 1] * (vv - K[1, 2]) / K[1, 1]) / K[0, 0]  # K[0,1] = skew, usually 0
    y = (vv - K[1, 2]) / K[1, 1]
    return torch.stack([x, y, torch.ones_like(x)], dim=-1)


def depth_to_camera_points(depth: Tensor, K: Tensor) -> Tensor:
    """depth: [H, W] metres, K: [3, 3] -> [H, W, 3] camera-space points (zero where depth is 0)."""
    rays = pixel_rays(depth.shape[-2], depth.shape[-1], K)
    return rays * depth[..., None].to(torch.float32)


def camera_to_world(points: Tensor, c2w: Tensor) -> Tensor:
    """points: [..., 3] camera space, c2w: [4, 4] -> [..., 3] world space."""
    c2w = c2w.to(points.dtype)
    return points @ c2w[:3, :3].T + c2w[:3, 3]


def world_to_pixels(points: Tensor, c2w: Tensor, K: Tensor, width: int, height: int, near: float
                    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """points [M, 3] world -> (u [M], v [M] long pixel column / row, z [M] camera depth, in_view [M]).

    In float64; the pixel holding a point is floor of its continuous coordinate (centres at
    +0.5).  in_view: z > near and the pixel inside the width x height image; u, v mean nothing
    elsewhere (z is clamped to `near` before the division).
    """
    w2c = torch.linalg.inv(c2w.double())
    cam = points.double() @ w2c[:3, :3].T + w2c[:3, 3]
    K = K.double()
    z = cam[:, 2]
    zc = z.clamp_min(near)
    u = torch.floor(K[0, 0] * cam[:, 0] / zc + K[0, 2]).long()
    v = torch.floor(K[1, 1] * cam[:, 1] / zc + K[1, 2]).long()
    in_view = (z > near) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    return u, v, z, in_view


def backproject_frames(scene: FramesWithDepth, frame_ids: Sequence[int], stride: int = 1,
                       max_points: int | None = None, seed: int = 0,
                       fill_holes: bool = False) -> tuple[Tensor, Tensor]:
    """World points [P, 3] and their colours [P, 3] (float32, [0, 1]) from valid depth pixels.

    frame_ids index scene frames; every stride-th pixel in both directions is used; if more than
    max_points remain, a uniform random subset (seeded, so initialisation is reproducible) is kept.
    fill_holes: pixels without depth are placed at their frame's largest valid depth instead of
    being dropped (`data.init.fill_holes`): with real sensor depth (holes, a range limit) the
    unseen background otherwise gets no Gaussian at all and densification does not reach it
    (docs/robustness.md: +6 dB held-out PSNR on the reproduced real capture).
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    points, colours = [], []
    for i in frame_ids:
        depth = scene.depths[i, ::stride, ::stride]
        rays = pixel_rays(scene.height, scene.width, scene.K[i], stride)
        valid = depth > 0
        if fill_holes and valid.any():
            depth = torch.where(valid, depth, depth[valid].max())
            valid = depth > 0
        cam = rays[valid] * depth[valid, None]
        points.append(camera_to_world(cam, scene.c2w[i]))
        colours.append(scene.images[i, ::stride, ::stride][valid])
    if not points:
        return torch.zeros(0, 3), torch.zeros(0, 3)
    pts, cols = torch.cat(points), torch.cat(colours)
    if max_points is not None and pts.shape[0] > max_points:
        gen = torch.Generator().manual_seed(int(seed))
        keep = torch.randperm(pts.shape[0], generator=gen)[:max_points]
        pts, cols = pts[keep], cols[keep]
    return pts.float().contiguous(), cols.float().contiguous()


def depth_to_normals(depth: Tensor, K: Tensor, max_rel_jump: float = 0.1) -> Tensor:
    """depth: [H, W] metres, K: [3, 3] -> [H, W, 3] unit camera-space normals facing the camera.

    Central differences of back-projected points; zero where the pixel or a neighbour is
    invalid, at the image border, or across a depth jump larger than max_rel_jump * depth
    (a silhouette edge has no meaningful surface normal).
    """
    depth = depth.to(torch.float32)
    pts = depth_to_camera_points(depth, K)
    out = torch.zeros_like(pts)
    if depth.shape[0] < 3 or depth.shape[1] < 3:
        return out
    du = pts[1:-1, 2:] - pts[1:-1, :-2]  # along +u (right)
    dv = pts[2:, 1:-1] - pts[:-2, 1:-1]  # along +v (down)
    # x right, y down, z forward: du x dv points away from the camera, so flip the order.
    n = torch.cross(dv, du, dim=-1)
    centre = depth[1:-1, 1:-1]
    neighbours = torch.stack([depth[1:-1, 2:], depth[1:-1, :-2], depth[2:, 1:-1], depth[:-2, 1:-1]])
    ok = (centre > 0) & (neighbours > 0).all(0)
    ok &= ((neighbours - centre).abs() <= max_rel_jump * centre).all(0)
    norm = n.norm(dim=-1, keepdim=True)
    ok &= norm[..., 0] > 0
    n = torch.where(ok[..., None], n / norm.clamp_min(1e-12), torch.zeros_like(n))
    # Guarantee camera-facing orientation even for skewed K.
    facing = (n * pts[1:-1, 1:-1]).sum(-1, keepdim=True) > 0
    out[1:-1, 1:-1] = torch.where(facing, -n, n)
    return out
