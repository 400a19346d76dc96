"""The training criterion: every loss term, its weight, and the multi-view warp term.

The LightningModule renders a view and hands the maps here; the criterion gathers the
unweighted terms of each part (RGB, the heads, the base's geometry regularisers, label
warping), weights them from conf/loss in one place, and returns the total and all terms (for
logging).  The warp term needs a second render (the neighbour view); the criterion asks the
module's `render` for it, with only the heads it needs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import torch
from torch import Tensor

from psplat.losses.photometric import rgb_loss
from psplat.losses.warp import warp_loss

WARP_DEPTHS = ("sensor", "rendered", "sensor_then_rendered")
#: pixels whose rendered opacity is below this are left out of the warp term: there the blended
#: semantic distribution is mostly empty space and its renormalised labels meaningless.
WARP_ALPHA_MIN = 0.5


@dataclass(frozen=True)
class WarpConfig:
    """conf/loss/default.yaml `warp:` (the values there are these defaults)."""

    offsets: tuple[int, ...] = (-2, -1, 1, 2)
    depth: str = "sensor_then_rendered"
    occlusion_tol: float | None = 0.05
    distance: str = "l1"
    head: str = "semantic"  # the key of the head whose channels are warped (rendered for the neighbour)
    logp_map: str = "semantic_logp"  # that head's map of per-pixel log-probabilities [H, W, C]

    def __post_init__(self):
        if self.depth not in WARP_DEPTHS:
            raise ValueError(f"loss.warp.depth must be sensor, rendered or sensor_then_rendered, got '{self.depth}'")

    @classmethod
    def from_mapping(cls, opts: Mapping | None) -> "WarpConfig":
        opts = dict(opts or {})
        if "offsets" in opts:
            opts["offsets"] = tuple(int(o) for o in opts["offsets"])
        return cls(**opts)


def warp_depth(sensor: Tensor, rendered: Tensor, mode: str) -> Tensor:
    """The depth that warps a view's pixels into its neighbour: [H, W] each -> [H, W].

    sensor: the RGB-D depth (0 = missing); rendered: the splatted depth (no gradient through it).
    """
    if mode == "sensor":
        return sensor
    if mode == "rendered":
        return rendered.detach()
    if mode == "sensor_then_rendered":
        return torch.where(sensor > 0, sensor, rendered.detach())
    raise ValueError(f"loss.warp.depth must be one of {WARP_DEPTHS}, got '{mode}'")


class Criterion:
    """Loss terms of one training view, weighted from conf/loss.

    weights: {term: weight}; every term that carries a gradient needs one (a missing weight is
    an error naming the key), and terms without gradient (l1, dssim, warp_valid) are logged only.
    """

    def __init__(self, weights: Mapping[str, float], ssim_lambda: float = 0.2,
                 warp: WarpConfig | None = None):
        self.weights = {k: float(v) for k, v in weights.items()}
        self.ssim_lambda = float(ssim_lambda)
        self.warp = warp or WarpConfig()

    @property
    def warp_on(self) -> bool:
        return self.weights.get("warp", 0.0) > 0

    def neighbour_offsets(self, heads) -> list[int] | None:
        """The data module's neighbour offsets: only when the warp term is on and there are heads."""
        return list(self.warp.offsets) if self.warp_on and len(heads) else None

    def required_maps(self, heads) -> set[str]:
        """Maps the criterion reads from a render, given the heads present."""
        need = {"rgb"}
        if self.warp_on and self.warp.head in heads:
            need |= {self.warp.logp_map, "depth", "alpha"}
        return need

    def check_heads(self, heads) -> None:
        """At build time: the warp term's channels need a head keyed loss.warp.head.

        A run with no heads at all (head=none, RGB only) has nothing to warp: the term is off.
        """
        if self.warp_on and len(heads) and self.warp.head not in heads:
            raise ValueError(
                f"loss.weights.warp={self.weights['warp']} warps the channels of the head keyed "
                f"'{self.warp.head}' (loss.warp.head, map loss.warp.logp_map={self.warp.logp_map}), but this "
                f"run's heads are {sorted(heads)}: set loss.warp.head to the head whose log-probability "
                "map to warp, or loss.weights.warp=0")

    # ------------------------------------------------------------------ terms
    def terms(self, maps: dict, view: dict, heads, base, render: Callable | None = None) -> dict[str, Tensor]:
        """Unweighted terms: rgb (+ l1, dssim for logging), each head's, the base's, warp."""
        rgb = rgb_loss(maps["rgb"], view["image"], self.ssim_lambda)
        terms = {"rgb": rgb["rgb"], "l1": rgb["l1"].detach(), "dssim": rgb["dssim"].detach()}
        for head in heads.values():
            terms.update(head.losses(maps, view))
        terms.update(base.geometry_losses(maps, view))
        if self.warp_on and "neighbour" in view and self.warp.head in heads and render is not None:
            terms.update(self.warp_terms(maps, view, render))
        return terms

    def warp_terms(self, maps: dict, view: dict, render: Callable) -> dict[str, Tensor]:
        """L_warp between this view and its neighbour, rendered in the same step (loss.warp.head only)."""
        key = self.warp.logp_map
        if key not in maps:
            raise KeyError(f"loss.warp.logp_map={key}: the head '{self.warp.head}' renders no such map "
                           f"(maps: {sorted(maps)})")
        nb = view["neighbour"]
        nb_maps = render(nb, heads=(self.warp.head,))
        depth_m = warp_depth(view["depth"], maps["depth"], self.warp.depth)
        depth_n = warp_depth(nb["depth"], nb_maps["depth"], self.warp.depth)
        loss, info = warp_loss(maps[key].exp(), depth_m, view["K"], view["c2w"],
                               nb_maps[key].exp(), nb["K"], nb["c2w"],
                               depth_n=depth_n, occlusion_tol=self.warp.occlusion_tol,
                               valid_m=maps["alpha"].detach() > WARP_ALPHA_MIN, distance=self.warp.distance)
        return {"warp": loss, "warp_valid": torch.tensor(info["valid_fraction"])}

    # ------------------------------------------------------------------ weighting
    def weigh(self, terms: dict[str, Tensor]) -> Tensor:
        """Σ weights[k] · terms[k] over the terms that carry a gradient."""
        active = [k for k, v in terms.items() if v.requires_grad]
        missing = [k for k in active if k not in self.weights]
        if missing:
            raise KeyError(f"loss terms {missing} have no weight in conf/loss (loss.weights.<term>)")
        return sum(self.weights[k] * terms[k] for k in active)

    def __call__(self, maps: dict, view: dict, heads, base, render: Callable | None = None
                 ) -> tuple[Tensor, dict[str, Tensor]]:
        terms = self.terms(maps, view, heads, base, render)
        return self.weigh(terms), terms
