"""Query-guided instance head (the paper's instance branch).

Each of N learnable instance queries is a feature f_q plus a 3D Gaussian (p_q, R_q, s_q).
For a scene Gaussian g at centre p_g with instance feature f_ins(g):

    A(q, g) = sigmoid(f_q · f_ins(g)) · φ_q(p_g) / φ_q(p_q) = sigmoid(f_q · f_ins) · exp(-½ m²)

with m the Mahalanobis distance of p_g under the query's Gaussian.  The Gaussian's instance
label is softmax_q(A(q, g) / τ): a softmax over values in [0, 1] is nearly uniform for many
queries, so the temperature τ sharpens it (default picked by experiment, see docs).  Labels are
alpha-blended into one map per query.

`attention="local"` computes A only for the Gaussians in the view frustum (the rasterizer's
visibility), `"global"` for all Gaussians and then selects the visible ones: same renders,
very different memory (the paper's Table IV).
"""

from __future__ import annotations

import logging
import math

import torch
from torch import Tensor, nn

from psplat.bases.base import ParamInit
from psplat.core.rotations import quat_to_rotmat
from psplat.heads.base import Head
from psplat.heads.label_filter import DEFAULT_EPS, check_options, filter_probabilities
from psplat.heads.query_init import kmeans_centres
from psplat.losses.instance import instance_losses

log = logging.getLogger(__name__)


def farthest_point_sample(points: Tensor, k: int, seed: int = 0) -> Tensor:
    """[P, 3] -> indices [k] of points spread over the cloud (greedy farthest-point sampling)."""
    g = torch.Generator().manual_seed(seed)
    p = points.detach().float().cpu()
    idx = torch.empty(k, dtype=torch.long)
    idx[0] = torch.randint(p.shape[0], (1,), generator=g)
    d = (p - p[idx[0]]).square().sum(-1)
    for i in range(1, k):
        idx[i] = d.argmax()
        d = torch.minimum(d, (p - p[idx[i]]).square().sum(-1))
    return idx


class InstanceQueries(nn.Module):
    """N queries, each a feature [D] and a 3D Gaussian (mean, log-scale, rotation)."""

    def __init__(self, num_queries: int, feature_dim: int):
        super().__init__()
        self.features = nn.Parameter(torch.randn(num_queries, feature_dim) * 0.1)
        self.means = nn.Parameter(torch.zeros(num_queries, 3))
        self.log_scales = nn.Parameter(torch.zeros(num_queries, 3))
        quats = torch.zeros(num_queries, 4)
        quats[:, 0] = 1
        self.quats = nn.Parameter(quats)
        # Largest allowed log σ (inf = unbounded); set from the initial σ in init_from_points.
        self.register_buffer("max_log_scale", torch.tensor(math.inf))

    @torch.no_grad()
    def init_from_points(self, points: Tensor, sigma: float | None = None, seed: int = 0,
                         max_sigma_ratio: float | None = None, centres: Tensor | None = None
                         ) -> None:
        """Spread the query centres over the scene; σ ≈ the side of each query's share of the volume.

        max_sigma_ratio bounds every axis of a query's σ at that multiple of the initial σ
        (None = unbounded); `clamp_scales_` enforces it after each optimiser step.
        """
        q = self.means.shape[0]
        if centres is None:
            centres = points[farthest_point_sample(points, q, seed)]
        self.means.copy_(centres)
        if sigma is None:
            extent = (points.max(0).values - points.min(0).values).clamp_min(1e-3)
            sigma = 0.75 * float(extent.prod() / q) ** (1 / 3)
        self.log_scales.fill_(math.log(sigma))
        if max_sigma_ratio is not None:
            if max_sigma_ratio <= 0:
                raise ValueError(f"head.query_max_sigma_ratio must be > 0 or null, got {max_sigma_ratio}")
            self.max_log_scale.fill_(math.log(sigma * max_sigma_ratio))

    @torch.no_grad()
    def clamp_scales_(self) -> None:
        """Project σ back under the bound.

        Why: per-frame matching never penalises one query for covering two instances that are
        never seen in the same frame, and widening σ only raises A(q, g) everywhere, so unbounded
        queries grow to span the room (σ of 1-4 m in a 6 m room, measured) and the spatial prior that
        keeps such instances apart fades.  The paper leaves the query extent unconstrained.
        """
        self.log_scales.clamp_(max=float(self.max_log_scale))

    def mahalanobis_sq(self, p: Tensor) -> Tensor:
        """p [M, 3] -> [M, Q] squared Mahalanobis distance under each query's Gaussian.

        m^2 = (p - mu)^T A (p - mu) with A = R diag(s^-2) R^T, expanded into quadratic-form
        features of p times per-query coefficients: one [M, 10] @ [10, Q] matmul instead of an
        [M, Q, 3] difference tensor, an einsum over it and their backward (the same value up
        to rounding; tests/rasterizers/test_instance_attention.py checks it against the
        difference form).  Both sides are first centred on the queries' mean centre, which
        keeps the expansion's cancellation at the size of the room, not of its coordinates.
        """
        rot = quat_to_rotmat(self.quats)  # [Q, 3, 3], columns = query axes
        scaled = rot * torch.exp(-self.log_scales)[:, None, :]  # R diag(1/s)
        a = scaled @ scaled.transpose(-1, -2)  # [Q, 3, 3] = R diag(s^-2) R^T
        centre = self.means.detach().mean(0)
        mu = self.means - centre
        x = p - centre
        a_mu = (a @ mu[:, :, None]).squeeze(-1)  # [Q, 3]
        coeffs = torch.cat([a[:, [0, 1, 2], [0, 1, 2]],  # x^2, y^2, z^2
                            a[:, [0, 0, 1], [1, 2, 2]],  # 2xy, 2xz, 2yz
                            -2.0 * a_mu,  # x, y, z
                            (mu * a_mu).sum(-1, keepdim=True)], dim=-1)  # 1
        feats = torch.cat([x * x, 2.0 * x[:, [0, 0, 1]] * x[:, [1, 2, 2]], x,
                           torch.ones_like(x[:, :1])], dim=-1)  # [M, 10]
        # m^2 >= 0; rounding of the expansion can dip just below near a query's centre
        return (feats @ coeffs.T).clamp_min(0.0)

    def attention(self, p: Tensor, f: Tensor) -> Tensor:
        """p [M, 3] Gaussian centres, f [M, D] instance features -> A [M, Q] in [0, 1]."""
        similarity = torch.sigmoid(f @ self.features.T)
        return similarity * torch.exp(-0.5 * self.mahalanobis_sq(p))


class InstanceHead(Head):
    key = "instance"

    def __init__(self, num_queries: int = 32, feature_dim: int = 32, temperature: float = 0.1,
                 attention: str = "local", feature_lr: float = 5e-3, lr: float = 5e-3,
                 query_sigma: float | None = None, query_max_sigma_ratio: float | None = None,
                 init_std: float = 0.1, seed: int = 0,
                 thing_ids: tuple[int, ...] = (), match_w_dice: float = 1.0, match_w_bce: float = 1.0,
                 match_max_dice_cost: float | None = None, match_co_owner_share: float | None = None,
                 edge_radius_px: int | None = None, edge_min_weight: float = 0.2,
                 filter_radius_px: int | None = None, filter_eps: float = DEFAULT_EPS):
        super().__init__()
        # head.label_filter_px: predictions snapped to the RGB render's edges (label_filter.py)

        check_options(filter_radius_px, filter_eps)
        self.filter_radius_px, self.filter_eps = filter_radius_px, filter_eps
        if attention not in ("local", "global"):
            raise ValueError(f"head.attention must be 'local' or 'global', got '{attention}'")
        self.queries = InstanceQueries(num_queries, feature_dim)
        self.num_queries = num_queries
        self.feature_dim = feature_dim
        self.temperature = temperature
        self.attention = attention
        self.feature_lr = feature_lr
        self.lr = lr
        self.query_sigma = query_sigma
        self.query_max_sigma_ratio = query_max_sigma_ratio
        self.query_anchors: Tensor | None = None  # [K, 3], set by use_query_anchors
        self.init_std = init_std
        self.seed = seed
        # Only thing classes carry instances; the matcher's cost weights come from conf/loss.
        self.register_buffer("thing_ids", torch.as_tensor(list(thing_ids), dtype=torch.long), persistent=False)
        self.match_w_dice = match_w_dice
        self.match_w_bce = match_w_bce
        if match_max_dice_cost is not None and not 0.0 < match_max_dice_cost <= 1.0:
            raise ValueError(f"loss.match.max_dice_cost must be in (0, 1] or null, got {match_max_dice_cost}")
        self.match_max_dice_cost = match_max_dice_cost
        if match_co_owner_share is not None and not 0.0 < match_co_owner_share <= 1.0:
            raise ValueError(f"loss.match.co_owner_share must be in (0, 1] or null, got {match_co_owner_share}")
        self.match_co_owner_share = match_co_owner_share
        self.edge_radius_px = edge_radius_px  # loss.edge_weight (psplat/losses/edge_weights.py)
        self.edge_min_weight = edge_min_weight

    def init_params(self, points: Tensor) -> dict[str, ParamInit]:
        # Centres: k-means of the anchors (pseudo-mask centres, see query_init.py) when given,
        # else farthest-point samples of the Gaussians; σ from the whole cloud either way.
        centres = None
        if self.query_anchors is not None:
            centres = kmeans_centres(self.query_anchors, self.num_queries, self.seed)
        self.queries.init_from_points(points, self.query_sigma, self.seed, self.query_max_sigma_ratio,
                                      centres=centres)
        g = torch.Generator().manual_seed(self.seed + 2)
        f = torch.randn(points.shape[0], self.feature_dim, generator=g) * self.init_std
        return {"ins_feat": ParamInit(f, self.feature_lr)}

    def use_query_anchors(self, anchors: Tensor) -> None:
        """Start the queries at anchors [K, 3] (K >= num_queries) instead of the Gaussians."""
        if anchors.ndim != 2 or anchors.shape[1] != 3:
            raise ValueError(f"query anchors must be [K, 3], got {tuple(anchors.shape)}")
        if anchors.shape[0] < self.num_queries:
            log.warning("only %d pseudo-mask anchors for %d queries: starting the queries from the "
                        "Gaussians instead", anchors.shape[0], self.num_queries)
            self.query_anchors = None
        else:
            self.query_anchors = anchors

    def after_step(self) -> None:
        self.queries.clamp_scales_()

    def gaussian_instance_labels(self, means: Tensor, feat: Tensor) -> Tensor:
        """[M, 3], [M, D] -> [M, Q] softmax over queries of A / τ."""
        return torch.softmax(self.queries.attention(means, feat) / self.temperature, dim=-1)

    def gaussian_channels(self, params, geom, ids: Tensor) -> Tensor:
        if self.attention == "local":
            return self.gaussian_instance_labels(geom.means.index_select(0, ids),
                                                 params["ins_feat"].index_select(0, ids))
        labels = self.gaussian_instance_labels(geom.means, params["ins_feat"])
        return labels.index_select(0, ids)

    def decode(self, blended: Tensor) -> dict[str, Tensor]:
        """blended [H, W, Q] -> instance_probs [H, W, Q] (renormalised by alpha), instance [H, W] = argmax + 1."""
        probs = blended / blended.sum(-1, keepdim=True).clamp_min(1e-8)
        return {"instance_probs": probs, "instance": probs.argmax(-1) + 1}

    def refine(self, maps: dict[str, Tensor]) -> None:
        """instance_probs / instance <- filtered by the RGB render (head.label_filter_px), so the
        cut between two objects follows the image's edges (predictions only)."""
        if self.filter_radius_px is None or "rgb" not in maps:
            return

        probs = filter_probabilities(maps["instance_probs"], maps["rgb"], self.filter_radius_px, self.filter_eps)
        maps["instance_probs"], maps["instance"] = probs, probs.argmax(-1) + 1

    def losses(self, maps: dict[str, Tensor], view: dict) -> dict[str, Tensor]:
        return instance_losses(maps["instance_probs"], view["pseudo_semantic"], view["pseudo_instance"],
                               self.thing_ids, self.match_w_dice, self.match_w_bce, self.match_max_dice_cost,
                               self.match_co_owner_share, self.edge_radius_px, self.edge_min_weight)

    @torch.no_grad()
    def gaussian_labels(self, params, geom) -> dict[str, Tensor]:
        labels = self.gaussian_instance_labels(geom.means, params["ins_feat"])
        return {"instance_query": labels.argmax(-1) + 1}
