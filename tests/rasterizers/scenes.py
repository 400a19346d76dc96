"""Scene and camera builders shared by the torch rasterizer tests (3DGS and 2DGS)."""

from __future__ import annotations

import math

import torch

F64 = torch.float64


def look_viewmat(yaw: float, pitch: float, eye: tuple[float, float, float]) -> torch.Tensor:
    """World->camera for a camera at `eye`, rotated by yaw (about y) then pitch (about x)."""
    cy_, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    ry = torch.tensor([[cy_, 0, sy], [0, 1, 0], [-sy, 0, cy_]], dtype=F64)
    rx = torch.tensor([[1, 0, 0], [0, cp, -sp], [0, sp, cp]], dtype=F64)
    c2w = torch.eye(4, dtype=F64)
    c2w[:3, :3] = ry @ rx
    c2w[:3, 3] = torch.tensor(eye, dtype=F64)
    return torch.linalg.inv(c2w)


def random_scene(seed: int, n: int, n_ch: int, *, centre=(0.0, 0.0, 3.0), spread=(1.0, 0.8, 0.6),
                  scale=(0.03, 0.25), opacity=(0.05, 1.0)):
    gen = torch.Generator().manual_seed(seed)
    means = (torch.randn(n, 3, generator=gen, dtype=F64) * torch.tensor(spread, dtype=F64)
             + torch.tensor(centre, dtype=F64))
    quats = torch.randn(n, 4, generator=gen, dtype=F64)
    scales = scale[0] + (scale[1] - scale[0]) * torch.rand(n, 3, generator=gen, dtype=F64)
    opac = opacity[0] + (opacity[1] - opacity[0]) * torch.rand(n, generator=gen, dtype=F64)
    colors = torch.randn(n, n_ch, generator=gen, dtype=F64)
    return means, quats, scales, opac, colors


def render(rast, scene, cam, background=None):
    means, quats, scales, opac, colors = scene
    proj = rast.project(means, quats, scales, opac, cam)
    return proj, rast.render(proj, colors[proj.ids], background)
