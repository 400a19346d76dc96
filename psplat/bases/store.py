"""The one store of per-Gaussian tensors.

Every per-Gaussian tensor (geometry of the base, colour, and the heads' semantic and instance
features) lives in one `ParameterDict`, trained by one fused Adam with one parameter group per
entry (`make_optimizer`).  Densification (gsplat's strategies) gathers every entry *and its
optimizer moments* with the same index, so rows stay aligned without anybody listing attribute
names by hand; the strategies expect one optimizer per entry, which `EntryOptimizer` views of
the shared Adam provide.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

ADAM_EPS = 1e-15  # 3DGS / gsplat's Adam eps


def adam_flags(groups: list[dict]) -> dict:
    """fused=True where torch has a fused Adam for every tensor (float CPU / CUDA tensors), else
    torch's default (foreach where it applies)."""
    params = [p for g in groups for p in g["params"]]
    fusable = all(p.device.type in ("cpu", "cuda") and p.is_floating_point() for p in params)
    return {"fused": True} if params and fusable else {}


class EntryOptimizer:
    """One store entry's view of the shared Adam: what gsplat's strategies read and edit per
    entry (``param_groups[0]["params"]`` and ``state[param]``, when densification replaces a
    tensor and gathers its exp_avg / exp_avg_sq rows).  Not an optimizer: it never steps."""

    def __init__(self, optimizer: torch.optim.Optimizer, group: int):
        self.optimizer = optimizer
        self.group = group

    @property
    def param_groups(self) -> list[dict]:
        return [self.optimizer.param_groups[self.group]]

    @property
    def state(self):
        return self.optimizer.state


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

    def param_groups(self) -> list[dict]:
        """One Adam parameter group per entry, in store order, named after the entry."""
        return [{"params": [p], "lr": self.lrs[k], "name": k} for k, p in self.params.items()]

    def make_optimizer(self, extra_groups: list[dict] = (), eps: float = ADAM_EPS
                       ) -> tuple[torch.optim.Adam, dict[str, "EntryOptimizer"]]:
        """One Adam over every entry (a parameter group each, then extra_groups, e.g. the
        heads' networks) -> (the optimizer, {entry: its EntryOptimizer view}).

        Why one: 8+ small Adams cost ~10 tensor ops per entry per step; the fused kernel does
        each tensor in one pass (measured ~3x less optimizer time, docs/performance.md).
        """
        groups = self.param_groups() + [dict(g) for g in extra_groups]
        opt = torch.optim.Adam(groups, eps=eps, **adam_flags(groups))
        return opt, {k: EntryOptimizer(opt, i) for i, k in enumerate(self.params)}

    def make_optimizers(self, eps: float = ADAM_EPS) -> dict[str, torch.optim.Optimizer]:
        """One Adam per tensor: the layout before make_optimizer (kept as the reference the
        tests compare the shared optimizer with, and for callers that want it)."""
        return {k: torch.optim.Adam([g], eps=eps) for k, g in zip(self.params,
                                                                   self.param_groups())}

    def resize_to(self, shapes: dict[str, torch.Size]) -> None:
        """Give every entry the row count of a checkpoint before its state dict is loaded.

        Densification changes the number of Gaussians, so a fresh module cannot load a
        checkpoint until its tensors have the checkpoint's shapes.
        """
        for k, shape in shapes.items():
            if k in self.params and self.params[k].shape != shape:
                self.params[k] = nn.Parameter(torch.zeros(shape, dtype=self.params[k].dtype,
                                                          device=self.params[k].device))
