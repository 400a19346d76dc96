"""Photometric terms: L_rgb = (1 - λ) L1 + λ (1 - SSIM), and PSNR.

SSIM is written here as a separable Gaussian filter (11 taps, σ = 1.5, the standard
constants) because torchmetrics' 2-D kernel costs ~30 ms per step on a 2-core CPU, a sizeable
share of a training step; `tests/losses/test_photometric.py` checks it equals torchmetrics.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def _gaussian_taps(size: int, sigma: float, device, dtype) -> Tensor:
    x = torch.arange(size, device=device, dtype=dtype) - (size - 1) / 2
    g = torch.exp(-(x**2) / (2 * sigma**2))
    return g / g.sum()


def ssim(pred: Tensor, target: Tensor, window: int = 11, sigma: float = 1.5,
         data_range: float = 1.0) -> Tensor:
    """Mean SSIM of images [H, W, C] or [B, C, H, W] (same reflect padding as torchmetrics)."""
    if pred.dim() == 3:
        pred, target = pred.permute(2, 0, 1)[None], target.permute(2, 0, 1)[None]
    b, c, h, w = pred.shape
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    taps = _gaussian_taps(window, sigma, pred.device, pred.dtype)
    # Filter the five moment maps at once: [B, 5C, H, W].
    stack = torch.cat([pred, target, pred * pred, target * target, pred * target], dim=1)
    kx = taps.view(1, 1, 1, window).repeat(5 * c, 1, 1, 1)
    ky = taps.view(1, 1, window, 1).repeat(5 * c, 1, 1, 1)
    pad = (window - 1) // 2
    # Reflect-pad so the filtered maps keep the image size, as torchmetrics does.
    stack = F.pad(stack, (pad, pad, pad, pad), mode="reflect")
    filt = F.conv2d(F.conv2d(stack, kx, groups=5 * c), ky, groups=5 * c)
    mu_x, mu_y, xx, yy, xy = filt.split(c, dim=1)
    sxx, syy = (xx - mu_x**2).clamp_min(0), (yy - mu_y**2).clamp_min(0)
    sxy = xy - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * sxy + c2)
    den = (mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2)
    return (num / den).mean()


def rgb_loss(pred: Tensor, target: Tensor, ssim_lambda: float = 0.2) -> dict[str, Tensor]:
    """pred, target [H, W, 3] -> unweighted terms {'l1', 'ssim'} and their blend 'rgb'."""
    l1 = (pred - target).abs().mean()
    s = ssim(pred, target)
    return {"l1": l1, "dssim": 1.0 - s, "rgb": (1.0 - ssim_lambda) * l1 + ssim_lambda * (1.0 - s)}


def psnr(pred: Tensor, target: Tensor, mask: Tensor | None = None) -> Tensor:
    """PSNR in dB for images in [0, 1]."""
    err = (pred.clamp(0, 1) - target) ** 2
    mse = err[mask].mean() if mask is not None else err.mean()
    return -10.0 * torch.log10(mse.clamp_min(1e-12))
