"""Per-image exposure / white balance estimated before training, from RGB-D overlap of views.

Why: the initial Gaussians take the colour of one training pixel each. With auto-exposure the
frames differ by up to 2x, so neighbouring Gaussians start with colours off by their source
frames' gains: a blotchy scene that a short schedule never smooths out (measured in
docs/robustness.md). With depth the gains can be read off the data before any training: a
surface point seen in frames i and j has colour c_j / c_i = g_j / g_i (a diffuse point, no
clipping), so

    log g_j - log g_i = median over shared pixels of (log c_j - log c_i)     (per channel)

for each pair of overlapping frames, and the log gains are the least-squares solution of these
pair equations with their mean over the frames fixed at 0 (the scene keeps the frames' average
exposure, as `ExposureGain` centres it). The median ignores view-dependent highlights and
occlusion errors; pixels near black or white (clipped) are left out.

Written here: no library in the environment estimates exposure from posed RGB-D frames
(gsplat's appearance options learn per-image embeddings during training).
"""

from __future__ import annotations

import dataclasses
import numbers

import torch
from torch import Tensor

from psplat.core.geometry import camera_to_world, pixel_rays


def pair_log_ratios(scene, i: int, j: int, samples: int, gen: torch.Generator,
                    lo: float = 0.03, hi: float = 0.97, depth_tol: float = 0.03,
                    min_pixels: int = 50) -> tuple[Tensor, int] | None:
    """Median per-channel log(c_j / c_i) over pixels of frame i that frame j also sees.

    -> ([3], number of pixels used), or None when fewer than `min_pixels` are shared.
    A pixel counts when its depth is valid in i, it projects inside j in front of the camera,
    j's depth there agrees within depth_tol x depth (not occluded), and both colours lie in
    (lo, hi) on every channel.
    """
    h, w = scene.height, scene.width
    depth_i = scene.depths[i]
    valid = (depth_i > 0).flatten().nonzero().squeeze(1)
    if valid.numel() < min_pixels:
        return None
    pick = valid[torch.randperm(valid.numel(), generator=gen)[:samples]]
    rays = pixel_rays(h, w, scene.K[i], 1).reshape(-1, 3)[pick]
    world = camera_to_world(rays * depth_i.flatten()[pick, None], scene.c2w[i])
    w2c = torch.linalg.inv(scene.c2w[j].double()).float()
    cam = world @ w2c[:3, :3].T + w2c[:3, 3]
    z = cam[:, 2]
    uv = cam @ scene.K[j].T
    u = (uv[:, 0] / z.clamp_min(1e-6)).floor().long()  # pixel centres at +0.5 (psplat's K)
    v = (uv[:, 1] / z.clamp_min(1e-6)).floor().long()
    inside = (z > 1e-3) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    if int(inside.sum()) < min_pixels:
        return None
    pick, z, u, v = pick[inside], z[inside], u[inside], v[inside]
    depth_j = scene.depths[j][v, u]
    seen = (depth_j > 0) & ((depth_j - z).abs() <= depth_tol * z)
    c_i = scene.images[i].reshape(-1, 3)[pick]
    c_j = scene.images[j][v, u]
    ok = seen & ((c_i > lo) & (c_i < hi) & (c_j > lo) & (c_j < hi)).all(1)
    if int(ok.sum()) < min_pixels:
        return None
    return (c_j[ok].log() - c_i[ok].log()).median(0).values, int(ok.sum())


def neighbours(c2w: Tensor, k: int) -> Tensor:
    """c2w [F, 4, 4] -> [F, k] indices of each camera's k most similar cameras (position plus
    viewing direction, both scaled to the path's extent), so pairs overlap."""
    centres, forward = c2w[:, :3, 3], c2w[:, :3, 2]
    extent = (centres - centres.mean(0)).norm(dim=1).mean().clamp_min(1e-6)
    d = torch.cdist(centres, centres) / extent + (1 - forward @ forward.T)
    d.fill_diagonal_(float("inf"))
    return d.topk(min(k, len(c2w) - 1), largest=False).indices


def estimate_log_gains(scene, frame_ids: list[int], k: int = 4, samples: int = 3000,
                       seed: int = 0) -> Tensor:
    """-> [len(frame_ids), 3] log gains of the frames, mean 0 over them (least squares over the
    pairs of each frame with its k nearest views; a frame in no usable pair gets 0)."""
    ids = [int(i) for i in frame_ids]
    n = len(ids)
    if n < 2 or not getattr(scene, "has_depth", True):
        return torch.zeros(n, 3)
    gen = torch.Generator().manual_seed(int(seed))
    rows, rhs, weights = [], [], []
    for a, nbrs in enumerate(neighbours(scene.c2w[ids], k).tolist()):
        for b in nbrs:
            found = pair_log_ratios(scene, ids[a], ids[b], samples, gen)
            if found is None:
                continue
            ratio, count = found
            row = torch.zeros(n)
            row[b], row[a] = 1.0, -1.0
            rows.append(row)
            rhs.append(ratio)
            weights.append(count ** 0.5)
    if not rows:
        return torch.zeros(n, 3)
    wt = torch.tensor(weights)[:, None]
    A, B = torch.stack(rows) * wt, torch.stack(rhs) * wt
    wsum = float(wt.sum())
    # The mean-zero gauge as one heavily weighted equation, and frames in no pair pinned to 0.
    lonely = (A.abs().sum(0) == 0).nonzero().squeeze(1)
    A = torch.cat([A, torch.full((1, n), wsum / n), torch.eye(n)[lonely] * wsum])
    B = torch.cat([B, torch.zeros(1 + len(lonely), 3)])
    sol = torch.linalg.lstsq(A.double(), B.double()).solution.float()
    return sol - sol.mean(0)


class _GainCorrected:
    """`scene.images` divided by each frame's gain on read (clamped to [0, 1]); same indexing."""

    def __init__(self, images, gains: Tensor):
        self.images, self.gains = images, gains  # gains [F, 3]

    @property
    def shape(self):
        return self.images.shape

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, index):
        frame = index[0] if isinstance(index, tuple) else index
        if isinstance(frame, Tensor) and frame.ndim == 0:
            frame = int(frame)
        if not isinstance(frame, numbers.Integral):
            raise TypeError("exposure-corrected images are read one frame at a time (scene.images[i, ...]), "
                            f"got index {index!r}")
        return (self.images[index] / self.gains[int(frame)]).clamp(0.0, 1.0)


def exposure_corrected(scene, gains: Tensor):
    """A shallow copy of the scene whose images read as image / gain (gains [F, 3]), for
    initialising the Gaussians' colours at the common exposure."""
    return dataclasses.replace(scene, images=_GainCorrected(scene.images, gains))
