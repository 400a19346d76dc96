"""Densification and pruning via gsplat's `DefaultStrategy` (pure torch, runs on CPU).

gsplat's strategy gathers every entry of the store and its Adam moments by the same index on
clone/split/prune, which is exactly the row-alignment the heads' features need.  We only add
a cap on the Gaussian count, because a CPU budget cannot afford unbounded growth.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor


def _capped_strategy_class():
    # gsplat is imported here, not at module import, so that `import psplat` stays light.
    from gsplat.strategy import DefaultStrategy

    class CappedDefaultStrategy(DefaultStrategy):
        """DefaultStrategy that stops growing once `max_gaussians` is reached (pruning goes on)."""

        max_gaussians: int = 0

        def _grow_gs(self, params, optimizers, state, step):
            if self.max_gaussians:
                # Each clone or split adds one Gaussian: keep only the `budget` candidates with
                # the largest view-space gradients so one refinement cannot overshoot the cap.
                budget = self.max_gaussians - len(params["means"])
                if budget <= 0:
                    return 0, 0
                grads = state["grad2d"] / state["count"].clamp_min(1)
                candidates = grads > self.grow_grad2d
                if int(candidates.sum()) > budget:
                    keep = torch.zeros_like(candidates)
                    keep[torch.topk(grads, budget).indices] = True
                    state["grad2d"] = torch.where(keep, state["grad2d"], torch.zeros_like(state["grad2d"]))
            return super()._grow_gs(params, optimizers, state, step)

    return CappedDefaultStrategy


class Densifier:
    """Thin adapter between the training step and gsplat's strategy (packed layout).

    Built from conf/densify/default.yaml (`_target_`, at `base.densify`); the defaults here are
    that file's values (tests/test_configs.py keeps them equal), where gsplat's own differ
    (refine_start_iter 500, reset_every 3000) for long GPU schedules.  max_gaussians: 0 = no cap.
    refine_stop_iter: the config ties it to trainer.max_steps; 15000 is gsplat's.  Any other
    DefaultStrategy option (grow_scale3d, prune_scale3d, ...) passes through as it is.
    """

    def __init__(self, enabled: bool = True, max_gaussians: int = 40000, refine_start_iter: int = 300,
                 refine_stop_iter: int = 15000, refine_every: int = 100, reset_every: int = 1000000,
                 grow_grad2d: float = 2.0e-4, prune_opa: float = 0.005, **strategy_kwargs: Any):
        self.enabled = enabled
        cls = _capped_strategy_class()
        self.strategy = cls(refine_start_iter=refine_start_iter, refine_stop_iter=refine_stop_iter,
                            refine_every=refine_every, reset_every=reset_every, grow_grad2d=grow_grad2d,
                            prune_opa=prune_opa, **strategy_kwargs)
        self.strategy.max_gaussians = int(max_gaussians)
        self.state: dict[str, Any] = {}

    def initialize(self, scene_scale: float) -> None:
        self.state = self.strategy.initialize_state(scene_scale=scene_scale)

    @staticmethod
    def info(means2d: Tensor, radii: Tensor, ids: Tensor, width: int, height: int) -> dict[str, Any]:
        """The packed-mode `info` dict gsplat's strategy reads (means2d [M,2], radii [M,2], ids [M])."""
        return {"means2d": means2d, "radii": radii, "gaussian_ids": ids, "width": width,
                "height": height, "n_cameras": 1}

    def pre_backward(self, params, optimizers, step: int, info: dict) -> None:
        if self.enabled:
            self.strategy.step_pre_backward(params, optimizers, self.state, step, info)

    def post_backward(self, params, optimizers, step: int, info: dict) -> None:
        if self.enabled:
            self.strategy.step_post_backward(params, optimizers, self.state, step, info, packed=True)
