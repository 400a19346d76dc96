"""Where the initial Gaussians come from, for scenes with and without depth.

    sensor depth    -> back-projected RGB-D pixels (psplat.core.geometry.backproject_frames)
    no depth        -> the reader's sparse points (COLMAP points3D, same world frame)
    neither         -> uniform random points in the training cameras' bounding box, grown by
                       the mean camera spacing, grey (3DGS's random initialisation; written here,
                       gsplat has no initialiser for it)
"""

from __future__ import annotations

import logging

import torch
from torch import Tensor

from psplat.core.geometry import backproject_frames

log = logging.getLogger("psplat")

RANDOM_POINTS = 20000


def initial_points(scene, init_cfg, seed: int = 0) -> tuple[Tensor, Tensor]:
    """-> (points [P, 3], colours [P, 3] in [0, 1]) for `module.init_gaussians`."""
    max_points = init_cfg.get("max_points")
    if getattr(scene, "has_depth", True):
        return backproject_frames(scene, scene.train_ids, stride=init_cfg.stride,
                                  max_points=max_points, seed=seed,
                                  fill_holes=bool(init_cfg.get("fill_holes", False)))
    gen = torch.Generator().manual_seed(int(seed))
    points = getattr(scene, "points", None)
    if points is not None and points.shape[0] > 0:
        colours = scene.point_colors if scene.point_colors is not None else torch.full_like(points, 0.5)
        if max_points is not None and points.shape[0] > max_points:
            keep = torch.randperm(points.shape[0], generator=gen)[:max_points]
            points, colours = points[keep], colours[keep]
        log.info("init: %d sparse points of the reader (no depth)", points.shape[0])
        return points.float().contiguous(), colours.float().contiguous()
    return random_in_camera_box(scene.c2w[scene.train_ids], int(init_cfg.get("random_points", RANDOM_POINTS)), gen)


def random_in_camera_box(c2w: Tensor, n: int, gen: torch.Generator) -> tuple[Tensor, Tensor]:
    """c2w [F, 4, 4] -> n uniform points in the camera centres' box, padded by the mean spacing
    between consecutive cameras (a room's walls lie beyond the cameras)."""
    centres = c2w[:, :3, 3].double()
    lo, hi = centres.min(0).values, centres.max(0).values
    step = (centres[1:] - centres[:-1]).norm(dim=-1).mean() if len(centres) > 1 else torch.tensor(1.0)
    pad = torch.maximum((hi - lo) * 0.5, step.expand(3)).clamp_min(0.5)
    lo, hi = lo - pad, hi + pad
    points = lo + (hi - lo) * torch.rand(n, 3, generator=gen, dtype=torch.float64)
    log.info("init: %d random points in the cameras' box %s..%s (no depth, no sparse points)", n,
             [round(v, 2) for v in lo.tolist()], [round(v, 2) for v in hi.tolist()])
    return points.float(), torch.full((n, 3), 0.5)
