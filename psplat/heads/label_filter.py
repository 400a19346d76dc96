"""Rendered label probabilities snapped to the rendered image's edges (a guided filter).

Why: noisy 2D masks leave the 3D labels' boundaries off by about a pixel in every direction
(each Gaussian's class is a vote of the views that see it, and every view's mask boundaries
are a few pixels off).  The model's own colour render of the same view has its edges where the
objects' are, so filtering the label probabilities with the render as guide pulls each label
boundary onto the nearest colour edge within `radius` pixels.  Used for predictions only
(evaluation, viewer, renders; never the training loss): `head.label_filter_px`.  Measured on the
room x noise ladder (docs/robustness.md, docs/results.md).

The filter is the colour guided filter of He, Sun and Tang ("Guided Image Filtering", ECCV
2010 / TPAMI 2013): per window, a ridge regression of the input on the guide's colour,
averaged over the windows that hold a pixel.  Written here on torch tensors because no
installed library runs it on the module's device (OpenCV's `ximgproc.guidedFilter` is in the
contrib build, which cannot sit beside `opencv-python-headless`).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

#: head.label_filter_px / label_filter_eps defaults (conf/head/panoptic.yaml says the same; a
#: test checks); also what a run folder saved before the keys existed is predicted with.
DEFAULT_RADIUS_PX = 6
DEFAULT_EPS = 1.0e-4
#: views up to this many pixels are filtered at full size; larger ones by the fast guided filter
#: (`auto_subsample`): 320 x 240, so a 640 x 480 view is solved at 320 x 240
FULL_SIZE_MAX_PX = 320 * 240
#: a channel whose largest probability in the view is below this is left out of the filter (0)
ACTIVE_MIN = 1.0e-3


def box_mean(x: Tensor, radius: int) -> Tensor:
    """[C, H, W] -> mean over the (2r+1)^2 window around each pixel, clipped at the image edge."""
    # Separable (a row mean, then a column mean): 2(2r+1) reads a pixel instead of (2r+1)^2, and
    # the clipped window is a rectangle, so the two clipped 1D means are its exact 2D mean.  (A
    # float64 running-sum version, radius-independent, measured slower on the CPU at r = 6.)
    k = 2 * radius + 1
    x = F.avg_pool2d(x[None], (1, k), stride=1, padding=(0, radius), count_include_pad=False)
    return F.avg_pool2d(x, (k, 1), stride=1, padding=(radius, 0), count_include_pad=False)[0]


def guided_filter(guide: Tensor, src: Tensor, radius: int, eps: float, chunk: int = 16,
                  subsample: int = 1) -> Tensor:
    """guide [K, H, W] (e.g. RGB in [0, 1]), src [C, H, W] -> filtered src [C, H, W].

    eps: the ridge weight on the per-window slope (in guide units squared): smaller follows the
    guide's edges more closely.  Linear in src, so channels that sum to 1 still do.  `chunk`
    source channels at a time bound the memory to about 4 x K x chunk maps.
    subsample s > 1: the fast guided filter (He and Sun, arXiv 1505.00996, 2015): the per-window
    coefficients are solved on the guide and source area-averaged to 1/s of the size, with the
    radius r / s, and bilinearly upsampled; the output is then a.I + b with the full-size guide,
    so edges stay sharp.  About s^2 times less work.
    """
    if radius < 1 or eps <= 0 or subsample < 1:
        raise ValueError(f"guided_filter: radius >= 1, eps > 0 and subsample >= 1 expected, got "
                         f"{radius}, {eps}, {subsample}")
    guide, src = guide.float(), src.float()
    full = guide.shape[1:]
    g = guide
    if subsample > 1:
        small = (-(-full[0] // subsample), -(-full[1] // subsample))  # ceil: every pixel covered
        g = F.interpolate(guide[None], size=small, mode="area")[0]
        radius = max(1, round(radius / subsample))
    k = g.shape[0]
    mean_i = box_mean(g, radius)  # [K, h, w]
    corr_ii = box_mean((g[:, None] * g[None]).flatten(0, 1), radius).view(k, k, *g.shape[1:])
    cov_ii = corr_ii - mean_i[:, None] * mean_i[None] + eps * torch.eye(k, device=g.device)[:, :, None, None]
    inv = torch.linalg.inv(cov_ii.permute(2, 3, 0, 1))  # [h, w, K, K], SPD (eps > 0)
    out = []
    for p in src.split(chunk):
        if subsample > 1:
            p = F.interpolate(p[None], size=g.shape[1:], mode="area")[0]
        mean_p = box_mean(p, radius)  # [c, h, w]
        corr_ip = box_mean((g[:, None] * p[None]).flatten(0, 1), radius).view(k, -1, *p.shape[1:])
        cov_ip = corr_ip - mean_i[:, None] * mean_p[None]  # [K, c, h, w]
        a = torch.einsum("hwij,jchw->ichw", inv, cov_ip)  # per-window slopes [K, c, h, w]
        b = mean_p - (a * mean_i[:, None]).sum(0)  # [c, h, w]
        mean_a = box_mean(a.flatten(0, 1), radius)  # [K * c, h, w]
        mean_b = box_mean(b, radius)
        if subsample > 1:
            mean_a = F.interpolate(mean_a[None], size=full, mode="bilinear", align_corners=False)[0]
            mean_b = F.interpolate(mean_b[None], size=full, mode="bilinear", align_corners=False)[0]
        out.append((mean_a.view(k, -1, *full) * guide[:, None]).sum(0) + mean_b)
    return torch.cat(out)


def auto_subsample(height: int, width: int) -> int:
    """The fast filter's factor for a view: 1 up to FULL_SIZE_MAX_PX pixels (every view the
    ladder in docs/robustness.md measured), then the smallest s that brings the view under it."""
    return max(1, math.ceil(math.sqrt(height * width / FULL_SIZE_MAX_PX)))


def filter_probabilities(probs: Tensor, rgb: Tensor, radius: int | None, eps: float) -> Tensor:
    """probs [H, W, C] (rows sum to 1), rgb [H, W, 3] -> the same filtered by the render (radius
    None = unchanged).  Clamped at 0 (the filter can overshoot a little) and renormalised."""
    if radius is None:
        return probs
    # Only the channels present in the view (a query of another room part is ~0 everywhere
    # here): the filter is linear, so a channel that is ~0 stays ~0, and a view of a large scene
    # sees a few of its hundred queries.
    active = probs.flatten(0, 1).amax(0) >= ACTIVE_MIN
    q = torch.zeros_like(probs)
    if bool(active.any()):
        src = probs[..., active].permute(2, 0, 1)
        q[..., active] = guided_filter(rgb.permute(2, 0, 1), src, int(radius), float(eps),
                                       subsample=auto_subsample(*probs.shape[:2])).permute(1, 2, 0).to(q.dtype)
    q = q.clamp_min(0.0)
    return q / q.sum(-1, keepdim=True).clamp_min(1e-8)


def check_options(radius: int | None, eps: float) -> None:
    if radius is not None and (int(radius) != radius or radius < 1):
        raise ValueError(f"head.label_filter_px must be a positive integer or null, got {radius}")
    if not eps > 0:
        raise ValueError(f"head.label_filter_eps must be > 0, got {eps}")
