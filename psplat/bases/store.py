"""The one store of per-Gaussian tensors.

Every per-Gaussian tensor (geometry of the base, colour, and the heads' semantic and instance
features) lives in one `ParameterDict` with one Adam optimizer per entry.  Densification
(gsplat's strategies) gathers every entry *and its optimizer moments* with the same index, so
rows stay aligned without anybody listing attribute names by hand.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class GaussianStore(nn.Module):
    def __init__(self):
        super().__init__()
        self.params = nn.ParameterDict()
        self.lrs: dict[str, float] = {}

    def add(self, name: str, value: Tensor, lr: float) -> None:
        """Register a per-Gaussian tensor (first dim = number of Gaussians)."""
        if name in self.params:
            raise KeyError(f"per-Gaussian tensor '{name}' is already in the store")
        if len(self.params) and value.shape[0] != self.num_gaussians:
            raise ValueError(f"'{name}' has {value.shape[0]} rows, the store has {self.num_gaussians}")
        self.params[name] = nn.Parameter(value.detach().clone().float())
        self.lrs[name] = float(lr)

    @property
    def num_gaussians(self) -> int:
        return next(iter(self.params.values())).shape[0] if len(self.params) else 0

    def check_aligned(self) -> None:
        n = {k: v.shape[0] for k, v in self.params.items()}
        if len(set(n.values())) > 1:
            raise RuntimeError(f"per-Gaussian tensors are not row-aligned: {n}")

    def make_optimizers(self, eps: float = 1e-15) -> dict[str, torch.optim.Optimizer]:
        """One Adam per tensor (the layout gsplat's strategies expect)."""
        return {k: torch.optim.Adam([{"params": [p], "lr": self.lrs[k], "name": k}], eps=eps)
                for k, p in self.params.items()}

    def resize_to(self, shapes: dict[str, torch.Size]) -> None:
        """Give every entry the row count of a checkpoint before its state dict is loaded.

        Densification changes the number of Gaussians, so a fresh module cannot load a
        checkpoint until its tensors have the checkpoint's shapes.
        """
        for k, shape in shapes.items():
            if k in self.params and self.params[k].shape != shape:
                self.params[k] = nn.Parameter(torch.zeros(shape, dtype=self.params[k].dtype,
                                                          device=self.params[k].device))
