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


def check_early_stop(assert_matches_reference, cam, *, scale, opacity, **kwargs) -> None:
    """150 large, nearly opaque primitives over a small image (many pixels saturate): the
    rasterizer agrees with its brute-force reference, the reference's early-stop rule really
    fires on > 25% of the pixels, and those pixels are opaque.

    assert_matches_reference(scene, cam, **kwargs) -> (proj, out, ref) is the test module's own.
    """
    scene = random_scene(3, 150, 4, spread=(0.6, 0.5, 0.8), scale=scale, opacity=opacity)
    _, out, ref = assert_matches_reference(scene, cam, **kwargs)
    stopped = ref["stopped"]
    assert stopped.float().mean() > 0.25  # the early-stop rule really was exercised
    # stopping needs T * (1 - alpha) <= 1e-4 with alpha <= 0.999, i.e. T <= 0.1 already
    assert float(out.alpha[stopped].min()) >= 0.9


# Placements every rasterizer culls the same way, seen by the identity camera of a 32x24 image
# with fx = 30 (half-width 16 px = 1.6 m at z = 3); each test appends the rows of its primitive.
CULLING_MEANS = [
    [0.0, 0.0, 3.0],     # 0 visible, centre
    [0.0, 0.0, -2.0],    # 1 behind the camera
    [0.0, 0.0, 0.005],   # 2 closer than near (0.01)
    [40.0, 0.0, 3.0],    # 3 far off to the right
    [0.0, -30.0, 3.0],   # 4 far above
    [0.0, 0.0, 2e4],     # 5 beyond far (1e4)
]


def culling_scene(extra_means: list[list[float]]) -> tuple[torch.Tensor, ...]:
    """(means, quats, scales, opacities, colors) of CULLING_MEANS + extra_means: axis-aligned,
    scale 0.2, opacity 0.7, random colours (seed 0)."""
    means = torch.tensor(CULLING_MEANS + extra_means, dtype=F64)
    n = means.shape[0]
    quats = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=F64).repeat(n, 1)
    colors = torch.randn(n, 3, dtype=F64, generator=torch.Generator().manual_seed(0))
    return means, quats, torch.full((n, 3), 0.2, dtype=F64), torch.full((n,), 0.7, dtype=F64), colors
