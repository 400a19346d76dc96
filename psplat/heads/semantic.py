"""Semantic head: label blending (LB, the paper's) or feature blending (FB, the ablation).

LB: each Gaussian's feature f_sem is decoded in 3D by an MLP + softmax into a class
distribution l_sem, and the distributions are alpha-blended: S = Σ l_sem(i) w_i.
FB: the features themselves are blended and a per-pixel MLP decodes the 2D feature map.
Predicted classes are the scene's class ids 1..C-1 (void, id 0, is never predicted).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from psplat.bases.base import ParamInit
from psplat.heads.base import Head
from psplat.heads.label_filter import DEFAULT_EPS, check_options, filter_probabilities
from psplat.losses.edge_weights import edge_weights


def mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.ReLU(inplace=True), nn.Linear(d_hidden, d_out))


class SemanticHead(Head):
    key = "semantic"

    def __init__(self, num_classes: int, blend: str = "label", feature_dim: int = 16,
                 hidden_dim: int = 64, feature_lr: float = 5e-3, lr: float = 1e-3,
                 init_std: float = 0.1, seed: int = 0, edge_radius_px: int | None = None,
                 edge_min_weight: float = 0.2, prior_power: float = 0.0,
                 log_prior: Tensor | None = None, filter_radius_px: int | None = None,
                 filter_eps: float = DEFAULT_EPS):
        super().__init__()
        # head.label_filter_px: predictions snapped to the RGB render's edges (label_filter.py)

        check_options(filter_radius_px, filter_eps)
        self.filter_radius_px, self.filter_eps = filter_radius_px, filter_eps
        # head.class_prior_power: predicted classes are argmax(log p - prior_power * log prior);
        # the training loss never sees it (psplat/heads/class_prior.py says why).
        if prior_power < 0:
            raise ValueError(f"head.class_prior_power must be >= 0, got {prior_power}")
        if prior_power > 0 and log_prior is None:
            raise ValueError("head.class_prior_power > 0 needs the pseudo masks' class prior (log_prior)")
        self.prior_power = float(prior_power)
        # loss.edge_weight: pixels near their pseudo mask's boundaries count less (losses/edge_weights.py)
        self.edge_radius_px = edge_radius_px
        self.edge_min_weight = edge_min_weight
        if blend not in ("label", "feature"):
            raise ValueError(f"head.blend must be 'label' or 'feature', got '{blend}'")
        self.blend = blend
        self.num_labels = num_classes - 1  # void excluded
        self.feature_dim = feature_dim
        self.feature_lr = feature_lr
        self.init_std = init_std
        self.seed = seed
        self.lr = lr
        # LB decodes per Gaussian (3D), FB per pixel (2D); same architecture either way.
        self.decoder = mlp(feature_dim, hidden_dim, self.num_labels)
        # Not persistent: it is read off the scene whenever the head is built, so checkpoints
        # saved before it existed load, and it follows the module's device.
        bias = torch.zeros(self.num_labels) if log_prior is None else self.prior_power * log_prior.float()
        if bias.shape != (self.num_labels,):
            raise ValueError(f"log_prior must have {self.num_labels} entries (classes 1..C-1), got {tuple(bias.shape)}")
        self.register_buffer("argmax_bias", bias, persistent=False)

    def init_params(self, points: Tensor) -> dict[str, ParamInit]:
        g = torch.Generator().manual_seed(self.seed + 1)  # seed 0 -> 1, the features' old fixed seed
        f = torch.randn(points.shape[0], self.feature_dim, generator=g) * self.init_std
        return {"sem_feat": ParamInit(f, self.feature_lr)}

    def gaussian_label_distribution(self, feat: Tensor) -> Tensor:
        """[M, D] -> [M, C-1] per-Gaussian class distribution (LB)."""
        return torch.softmax(self.decoder(feat), dim=-1)

    def gaussian_channels(self, params, geom, ids: Tensor) -> Tensor:
        feat = params["sem_feat"].index_select(0, ids)  # backward index_add, not index_put
        return self.gaussian_label_distribution(feat) if self.blend == "label" else feat

    def decode(self, blended: Tensor) -> dict[str, Tensor]:
        """blended [H, W, C-1] (LB) or [H, W, D] (FB) -> semantic_logp [H,W,C-1], semantic [H,W] ids."""
        if self.blend == "label":
            # Blended distributions sum to alpha; renormalise before taking the log.
            probs = blended / blended.sum(-1, keepdim=True).clamp_min(1e-8)
            logp = torch.log(probs.clamp_min(1e-8))
        else:
            logp = F.log_softmax(self.decoder(blended), dim=-1)
        return {"semantic_logp": logp, "semantic": self.predicted_class(logp)}

    def refine(self, maps: dict[str, Tensor]) -> None:
        """semantic <- the prior-adjusted argmax of the probabilities filtered by the RGB render
        (head.label_filter_px; semantic_logp stays the model's own)."""
        if self.filter_radius_px is None or "rgb" not in maps:
            return

        probs = filter_probabilities(maps["semantic_logp"].exp(), maps["rgb"], self.filter_radius_px, self.filter_eps)
        maps["semantic"] = self.predicted_class(torch.log(probs.clamp_min(1e-8)))

    def predicted_class(self, logp: Tensor) -> Tensor:
        """[..., C-1] log-probabilities (or logits) -> [...] class ids 1..C-1, prior-adjusted."""
        if self.prior_power > 0:
            logp = logp - self.argmax_bias
        return logp.argmax(-1) + 1

    def losses(self, maps: dict[str, Tensor], view: dict) -> dict[str, Tensor]:
        labels = view["pseudo_semantic"].long()
        target = (labels - 1).reshape(-1)  # void (0) -> -1, ignored
        logp = maps["semantic_logp"].reshape(-1, self.num_labels)
        valid = target >= 0
        if not valid.any():
            return {"sem": logp.sum() * 0.0}
        if self.edge_radius_px is None:
            return {"sem": F.nll_loss(logp, target, ignore_index=-1)}

        w = edge_weights(labels, int(self.edge_radius_px), float(self.edge_min_weight)).reshape(-1)[valid]
        nll = -logp[valid].gather(1, target[valid, None])[:, 0]
        return {"sem": (w * nll).sum() / w.sum()}

    @torch.no_grad()
    def gaussian_labels(self, params, geom) -> dict[str, Tensor]:
        """Per-Gaussian class id [N] (for the PLY); FB decodes the raw feature the same way."""
        return {"semantic_class": self.predicted_class(self.decoder(params["sem_feat"]))}
