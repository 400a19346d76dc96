"""What a head is: per-Gaussian tensors in the shared store, channels to blend, maps, losses."""

from __future__ import annotations

from torch import Tensor, nn

from psplat.bases.base import GaussianGeometry, ParamInit


class Head(nn.Module):
    """A head adds per-Gaussian tensors to the store and blends its own channels.

    Its small networks (an MLP, instance queries) are ordinary `nn.Module` parameters of the
    head and are optimised by the head's own optimizer; its per-Gaussian tensors live in the
    store so densification keeps them aligned with the Gaussians.
    """

    #: name of the head; its maps and losses are prefixed with it
    key: str = ""
    #: learning rate of the head's networks (not of its per-Gaussian tensors)
    lr: float = 1e-3

    def init_params(self, points: Tensor) -> dict[str, ParamInit]:
        """points [N, 3] initial Gaussian centres -> per-Gaussian tensors to add to the store."""
        return {}

    def gaussian_channels(self, params, geom: GaussianGeometry, ids: Tensor) -> Tensor:
        """Per-Gaussian channels to alpha-blend, for the visible Gaussians `ids` [M] -> [M, C]."""
        raise NotImplementedError

    def decode(self, blended: Tensor) -> dict[str, Tensor]:
        """Blended channels [H, W, C] -> named maps (e.g. semantic logits/probabilities)."""
        raise NotImplementedError

    def refine(self, maps: dict[str, Tensor]) -> None:
        """Predictions only (the module in eval mode): improve this head's maps in place with the
        view's other maps (e.g. the RGB render, psplat/heads/label_filter.py).  Default: none."""

    def losses(self, maps: dict[str, Tensor], view: dict) -> dict[str, Tensor]:
        """Unweighted loss terms against the view's pseudo masks."""
        raise NotImplementedError

    def after_step(self) -> None:
        """Called after every optimiser step (e.g. to project parameters back into bounds)."""

    def gaussian_labels(self, params, geom: GaussianGeometry) -> dict[str, Tensor]:
        """Per-Gaussian hard labels for export (e.g. class id, query id), [N] each."""
        return {}
