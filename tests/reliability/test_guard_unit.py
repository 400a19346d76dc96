"""The divergence guard's tests of finiteness and escape on hand-built tensors (no training)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
from omegaconf import OmegaConf

from psplat.train.divergence import (
    ESCAPE_FACTOR,
    DivergenceError,
    DivergenceGuard,
    _finite_flags,
)


def test_finite_flags_match_isfinite_all_elementwise():
    rng = torch.Generator().manual_seed(0)
    tensors = [torch.randn(1000, 3, generator=rng) for _ in range(6)]
    tensors[1][17, 2] = float("nan")
    tensors[2][999, 0] = float("-inf")
    tensors[3][:] = 3e38  # every entry finite, their sum overflows: must not be flagged
    tensors[4] = torch.empty(0, 3)
    assert _finite_flags(tensors) == [bool(torch.isfinite(t).all()) for t in tensors]
    assert _finite_flags(tensors) == [True, False, False, True, True, True]


def _setup(n=5000):
    means = torch.nn.Parameter(torch.randn(n, 3))
    module = torch.nn.Module()
    module.p = torch.nn.ParameterDict({"means": means, "colors": torch.nn.Parameter(torch.rand(n, 3))})
    module.store = SimpleNamespace(params=module.p)
    module.scene_scale = 1.5
    cfg = OmegaConf.create({"loss": {"weights": {"rgb": 1.0, "sem": 2.0}},
                            "base": {"params": {"lr_means": 1.6e-4, "lr_colors": 1e-2}}})
    trainer = SimpleNamespace(global_step=7, callback_metrics={"train/rgb": torch.tensor(0.3),
                                                               "train/sem": torch.tensor(1.2)})
    guard = DivergenceGuard(cfg)
    guard.on_train_start(trainer, module)
    return guard, module, trainer


def test_guard_passes_a_healthy_step_and_names_a_nan_term():
    guard, module, trainer = _setup()
    guard.on_train_batch_end(trainer, module, torch.tensor(1.5), None, 0)  # nothing raised
    trainer.callback_metrics["train/sem"] = torch.tensor(float("nan"))
    with pytest.raises(DivergenceError, match=r"step 7; non-finite loss terms: sem.*loss\.weights\.sem=2"):
        guard.on_train_batch_end(trainer, module, torch.tensor(float("nan")), None, 0)


def test_guard_stops_when_most_gaussians_leave_the_scene():
    guard, module, trainer = _setup()
    with torch.no_grad():
        module.p["means"][: 2000] += 2 * ESCAPE_FACTOR * module.scene_scale  # 40%: not yet
    guard.on_train_batch_end(trainer, module, torch.tensor(1.0), None, 0)
    with torch.no_grad():
        module.p["means"][: 3000] += 2 * ESCAPE_FACTOR * module.scene_scale  # 60%
    # The means' learning rate is named first, though another lr is larger.
    first = r"lower the largest\): base\.params\.lr_means=0\.00016, base\.params\.lr_colors"
    with pytest.raises(DivergenceError, match=r"60% of the Gaussians.*" + first):
        guard.on_train_batch_end(trainer, module, torch.tensor(1.0), None, 0)
