"""Per-image exposure / white-balance compensation: an affine colour transform per training image.

Real captures change exposure and white balance from frame to frame (auto-exposure). Without a
model of it, the Gaussians' colours average the frames' exposures and every frame's residual
is blamed on geometry. Here each training image i gets

    rgb_i' = A_i rgb + b_i        (A_i [3, 3], b_i [3]; identity and zero at the start)

applied to the rendered colour before the photometric loss (the affine colour model of
Urban Radiance Fields / NeRF-W-style appearance codes, without a network). It is *off at test
time* and never touches the semantic / instance channels, so held-out PSNR measures the scene's
own radiance and the labels are untouched.

A global exposure change can be put in the Gaussians' colours or in every A_i alike; left free,
the transforms drift together (measured: a +0.034 common bias, so held-out renders came out
too dark). The transforms are therefore centred: the mean over the training images of
(A_i - I, b_i) is subtracted, so the Gaussians hold the training images' average exposure.
A small L2 pull to the identity keeps the rest well-conditioned.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from psplat.multiview.exposure import estimate_log_gains, exposure_corrected


class ExposureCompensation(nn.Module):
    def __init__(self, num_images: int, lr: float = 2e-2, reg: float = 1e-2,
                 train_ids: list[int] | None = None):
        """num_images: frames of the scene (indexed by a view's `index`); lr: Adam rate;
        reg: weight of the mean squared deviation from the identity transform;
        train_ids: the images whose transforms are centred (default: all)."""
        super().__init__()
        if num_images < 1:
            raise ValueError(f"appearance needs at least one image, got {num_images}")
        self.lr = float(lr)
        self.reg = float(reg)
        ids = list(range(num_images)) if train_ids is None else [int(i) for i in train_ids]
        if not ids or min(ids) < 0 or max(ids) >= num_images:
            raise ValueError(f"appearance train_ids must be non-empty and within 0..{num_images - 1}")
        self.register_buffer("train_ids", torch.tensor(ids, dtype=torch.long), persistent=False)
        # [num_images, 3, 4]: A - I in the first three columns, b in the last.
        self.delta = nn.Parameter(torch.zeros(num_images, 3, 4))

    def centred(self, index: int) -> Tensor:
        """[3, 4] (A - I | b) of image `index`, minus the training images' mean."""
        return self.delta[int(index)] - self.delta[self.train_ids].mean(0)

    def forward(self, rgb: Tensor, index: int, target: Tensor | None = None) -> Tensor:
        """rgb [H, W, 3] rendered colour of image `index` -> that image's exposure of it."""
        if not 0 <= int(index) < self.delta.shape[0]:
            raise IndexError(f"appearance: image index {index} outside 0..{self.delta.shape[0] - 1}")
        d = self.centred(index)
        A = torch.eye(3, device=rgb.device, dtype=rgb.dtype) + d[:, :3]
        return rgb @ A.T + d[:, 3]

    def regularizer(self) -> Tensor:
        return self.reg * self.delta.pow(2).mean()

    def transform(self, index: int) -> tuple[Tensor, Tensor]:
        """(A [3, 3], b [3]) of image `index` (for inspection and tests)."""
        d = self.centred(index).detach()
        return torch.eye(3) + d[:, :3], d[:, 3]


class ExposureGain(nn.Module):
    """Per-training-image RGB gain g_i [3], estimated in closed form, not learned.

    At each visit of image i: g = <r, t> / <r, r> per channel between the (detached) render r
    and the image t (the least-squares gain), averaged into a running estimate (`momentum`),
    then centred: the geometric mean over the training images seen so far is divided out, so
    the Gaussians hold the average exposure. Measured against the learned affine transform: a
    learned per-image transform is visited only max_steps / num_train_frames times (8 in the
    500-step schedule), too few Adam steps to converge; a closed-form gain needs none.

    With prior="views" the gains start, before training, from the RGB-D overlap of the training
    views (`psplat.multiview.exposure`, ~0.6% rms error on the generator's planted gains against
    ~4.6% for the per-visit estimate after 500 steps), and the initial Gaussians take their
    colours from the exposure-normalised images: without that, each starts at its source
    frame's exposure and the scene begins blotchy (docs/robustness.md).
    """

    lr = 0.0
    SATURATED = 254.5 / 255  # an 8-bit pixel at 255 was clipped by the camera

    def __init__(self, num_images: int, momentum: float = 0.5, train_ids: list[int] | None = None,
                 min_gain: float = 0.25, max_gain: float = 4.0, prior: str = "none"):
        """prior: "none" (the first visit's estimate starts each gain) or "views" (start from
        `psplat.multiview.exposure`'s gains of the RGB-D overlap between views, set by `prepare`);
        momentum: weight of the running estimate against each visit's (0.9+ with a prior)."""
        super().__init__()
        if num_images < 1 or not 0.0 <= momentum <= 1.0:
            raise ValueError(f"appearance: need num_images >= 1 and momentum in [0, 1], got {num_images}, {momentum}")
        if prior not in ("none", "views"):
            raise ValueError(f"appearance.prior must be none or views, got '{prior}' (conf/appearance/gain.yaml)")
        if momentum == 1.0 and prior == "none":
            raise ValueError("appearance.momentum=1 freezes the gains: it needs appearance.prior=views")
        self.momentum, self.min_gain, self.max_gain = float(momentum), float(min_gain), float(max_gain)
        self.prior = prior
        ids = list(range(num_images)) if train_ids is None else [int(i) for i in train_ids]
        self.register_buffer("train_mask", torch.zeros(num_images, dtype=torch.bool), persistent=False)
        self.train_mask[ids] = True
        self.register_buffer("log_gain", torch.zeros(num_images, 3))
        self.register_buffer("seen", torch.zeros(num_images, dtype=torch.bool))

    @torch.no_grad()
    def set_prior(self, log_gains: Tensor, ids: list[int]) -> None:
        """log_gains [len(ids), 3]: starting gains of images `ids` (counted as seen)."""
        self.log_gain[ids] = log_gains.to(self.log_gain).clamp(math.log(self.min_gain), math.log(self.max_gain))
        self.seen[ids] = True

    def prepare(self, scene, seed: int = 0):
        """Before the Gaussians exist: with prior="views", estimate the training images' gains
        from the scene's RGB-D overlap and return the scene read at the common exposure (the
        initial Gaussians' colours come from it); otherwise the scene itself."""
        if self.prior != "views" or not getattr(scene, "has_depth", True):
            return scene  # without depth the gains start from their first visit

        ids = self.train_mask.nonzero().squeeze(1).tolist()
        self.set_prior(estimate_log_gains(scene, ids, seed=seed), ids)
        return exposure_corrected(scene, self.log_gain.exp())

    @torch.no_grad()
    def _update(self, rgb: Tensor, target: Tensor, index: int) -> None:
        r, t = rgb.detach().reshape(-1, 3), target.reshape(-1, 3).to(rgb)
        # Clipped pixels say only "at least this bright": they would bias the gain low.
        keep = (t < self.SATURATED).all(1, keepdim=True).to(r)
        r, t = r * keep, t * keep
        g = ((r * t).sum(0) / (r * r).sum(0).clamp_min(1e-8)).clamp(self.min_gain, self.max_gain)
        m = self.momentum if self.seen[index] else 0.0
        self.log_gain[index] = m * self.log_gain[index] + (1 - m) * g.log()
        self.seen[index] = True

    def gain(self, index: int) -> Tensor:
        """[3] centred gain of image `index` (1 for an image never seen in training)."""
        seen = self.seen & self.train_mask
        if not self.seen[index] or not seen.any():
            return torch.ones(3, device=self.log_gain.device)
        return (self.log_gain[index] - self.log_gain[seen].mean(0)).exp()

    def forward(self, rgb: Tensor, index: int, target: Tensor | None = None) -> Tensor:
        """rgb [H, W, 3] rendered colour of training image `index`; target [H, W, 3] that image."""
        index = int(index)
        if not 0 <= index < self.log_gain.shape[0]:
            raise IndexError(f"appearance: image index {index} outside 0..{self.log_gain.shape[0] - 1}")
        if self.training and target is not None:
            if self.momentum < 1.0:
                self._update(rgb, target, index)
            out = rgb * self.gain(index).to(rgb)
            # The camera clipped where the image is white: brighter than white there is no error.
            clipped = (target.to(rgb) >= self.SATURATED) & (out > 1.0)
            return torch.where(clipped, out.clamp(max=1.0), out)
        return rgb * self.gain(index).to(rgb)

    def regularizer(self) -> Tensor:
        return torch.zeros((), device=self.log_gain.device)


def build_appearance(cfg, num_images: int, train_ids: list[int] | None = None) -> nn.Module | None:
    """conf/appearance/<name>.yaml -> the compensation module, or None when `kind: none`."""
    if cfg is None or cfg.get("kind", "none") == "none":
        return None
    if cfg.kind == "affine":
        return ExposureCompensation(num_images, lr=cfg.lr, reg=cfg.reg, train_ids=train_ids)
    if cfg.kind == "gain":
        return ExposureGain(num_images, momentum=cfg.momentum, train_ids=train_ids,
                            prior=cfg.get("prior", "none"))
    raise ValueError(f"appearance.kind must be none, affine or gain, got '{cfg.kind}' (conf/appearance/)")


def prepare_appearance(appearance: nn.Module | None, scene, seed: int = 0):
    """The scene the initial Gaussians are read from: `appearance.prepare(scene)` where the model
    has one (exposure-normalised colours), else the scene itself."""
    prepare = getattr(appearance, "prepare", None)
    return scene if prepare is None else prepare(scene, seed=seed)
