"""The training criterion: every loss term, its weight, and the multi-view warp term.

The LightningModule renders a view and hands the maps here; the criterion gathers the
unweighted terms of each part (RGB, the heads, the base's geometry regularisers, label
warping), weights them from conf/loss in one place, and returns the total and all terms (for
logging).  The warp term needs a second render (the neighbour view); the criterion asks the
module for it: only the warped head's channels, geometry held fixed, at loss.warp.scale of
the resolution, every loss.warp.every steps from loss.warp.start_step on.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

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
    start_step: int = 0  # the term is on from this training step (the paper: from the start)
    every: int = 1  # ... on every `every`-th step only (the neighbour render is the term's cost)
    scale: float = 1.0  # the neighbour is rendered at this fraction of its resolution

    def __post_init__(self):
        if self.depth not in WARP_DEPTHS:
            raise ValueError(f"loss.warp.depth must be sensor, rendered or sensor_then_rendered, got '{self.depth}'")
        if self.start_step < 0 or self.every < 1:
            raise ValueError(f"loss.warp.start_step must be >= 0 and loss.warp.every >= 1, "
                             f"got {self.start_step} and {self.every}")
        if not 0.0 < self.scale <= 1.0:
            raise ValueError(f"loss.warp.scale must be in (0, 1], got {self.scale}")

    def active_at(self, step: int | None) -> bool:
        """Whether the term runs at this training step (None: no step known, always)."""
        if step is None:
            return True
        return step >= self.start_step and (step - self.start_step) % self.every == 0

    @classmethod
    def from_mapping(cls, opts: Mapping | None) -> WarpConfig:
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
    def terms(self, maps: dict, view: dict, heads, base, render: Callable | None = None,
              step: int | None = None) -> dict[str, Tensor]:
        """Unweighted terms: rgb (+ l1, dssim for logging), each head's, the base's, warp.

        render(view, head_key, scale) -> the neighbour's maps (PanopticSplatting.render_labels);
        step: the training step (loss.warp.start_step / every), None = the warp term every call.
        """
        rgb = rgb_loss(maps["rgb"], view["image"], self.ssim_lambda)
        terms = {"rgb": rgb["rgb"], "l1": rgb["l1"].detach(), "dssim": rgb["dssim"].detach()}
        for head in heads.values():
            terms.update(head.losses(maps, view))
        terms.update(base.geometry_losses(maps, view))
        if (self.warp_on and "neighbour" in view and self.warp.head in heads and render is not None
                and self.warp.active_at(step)):
            terms.update(self.warp_terms(maps, view, render))
        return terms

    def warp_terms(self, maps: dict, view: dict, render: Callable) -> dict[str, Tensor]:
        """L_warp between this view and its neighbour (loss.warp.head only).

        This view's render is the target (no gradient: it already gets the pseudo-label terms
        of this step); the neighbour, rendered with its geometry fixed, is what moves, and only
        through its labels: the term is meant to make the labels of a surface point agree
        across views, not to move, grow or fade Gaussians until they do. Every frame is the
        target of some steps and the neighbour of others, so in expectation both sides of the
        paper's symmetric term are trained.
        """
        key = self.warp.logp_map
        if key not in maps:
            raise KeyError(f"loss.warp.logp_map={key}: the head '{self.warp.head}' renders no such map "
                           f"(maps: {sorted(maps)})")
        nb = view["neighbour"]
        nb_maps = render(nb, self.warp.head, self.warp.scale)
        if key not in nb_maps:
            raise KeyError(f"loss.warp.logp_map={key}: the neighbour render of head '{self.warp.head}' "
                           f"has no such map (maps: {sorted(nb_maps)})")
        depth_m = warp_depth(view["depth"], maps["depth"], self.warp.depth)
        depth_n = warp_depth(_resize_depth(nb["depth"], nb_maps["depth"].shape), nb_maps["depth"],
                             self.warp.depth)
        loss, info = warp_loss(maps[key].detach().exp(), depth_m, view["K"], view["c2w"],
                               nb_maps[key].exp(), nb_maps.get("K", nb["K"]), nb["c2w"],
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

    def __call__(self, maps: dict, view: dict, heads, base, render: Callable | None = None,
                 step: int | None = None) -> tuple[Tensor, dict[str, Tensor]]:
        terms = self.terms(maps, view, heads, base, render, step)
        return self.weigh(terms), terms


def _resize_depth(depth: Tensor, shape: tuple[int, ...]) -> Tensor:
    """Sensor depth [H, W] -> [h, w] by nearest lookup (a reduced-resolution neighbour render).

    Nearest, not an average: averaging across an occlusion edge invents depths of neither
    surface, and 0 (missing) would leak into valid pixels.
    """
    if tuple(depth.shape) == tuple(shape):
        return depth
    return torch.nn.functional.interpolate(depth[None, None], size=tuple(shape), mode="nearest-exact")[0, 0]
