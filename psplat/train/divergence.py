"""Stops a run whose training diverges, naming the step and the likely keys.

A non-finite loss term or parameter, or most Gaussians flung far out of the scene (more than
ESCAPE_FACTOR x the scene scale from where they started: a huge means learning rate does this
with every value still finite), stops training at the end of that step with `DivergenceError`
(exit code 1 from train.py) naming the step, the non-finite terms and the config keys most
likely responsible. No metrics.json is written. `checkpoints/last.ckpt` is then the last periodic
checkpoint (every trainer.checkpoint_every steps) *before* the divergence: Lightning runs
checkpointing after this callback, so a checkpoint of non-finite parameters is never written.
It is a checkpoint of the diverging settings, for inspection or to resume with other loss weights
(those apply on resume). Learning rates are part of its optimizer state and would come back with
it, so `resume=` with changed learning rates is refused (psplat.train.checkpoints): after a
learning-rate divergence, start a new run (no resume=) with the lower rate.
"""

from __future__ import annotations

import logging

import lightning as L
import torch
from omegaconf import DictConfig

log = logging.getLogger("psplat")

from psplat.train.checkpoints import CONFIG_KEY
from psplat.train.config_checks import likely_keys, resolved_dict

# Half the Gaussians this many scene scales from their starting centroid = they left the scene
# (a real scene keeps nearly all within a few scales; lr_means=1e6 sends them ~1e6 scales away).
ESCAPE_FACTOR = 100.0


class DivergenceError(RuntimeError):
    """Training produced a non-finite loss or parameter."""


ESCAPE_SAMPLE = 8192  # Gaussians the escape test looks at (a fixed stride: no RNG is consumed)


@torch.no_grad()
def _finite_flags(tensors: list[torch.Tensor]) -> list[bool]:
    """Per tensor: are all entries finite?  Sums first, stacked, one device->host copy (a GPU
    sync per step, not per tensor; `isfinite(t).all()` per tensor also costs ~50x more on CPU).
    A NaN/inf makes its sum non-finite; only those tensors are checked entry by entry (a sum can
    also overflow on huge but finite values)."""
    if not tensors:
        return []
    device = tensors[-1].device  # the parameters' (they come last): one copy back
    sums = torch.stack([t.detach().float().sum().to(device) for t in tensors])
    ok = torch.isfinite(sums).cpu().tolist()
    return [True if good else bool(torch.isfinite(t).all()) for good, t in zip(ok, tensors)]


class DivergenceGuard(L.Callback):
    """Stops training at the first step whose loss terms or parameters are not finite.

    Also stores the run's resolved config in every checkpoint (`CONFIG_KEY`), so that
    `check_resume` can say which setting a mismatched checkpoint differs in.
    """

    def __init__(self, cfg: DictConfig):
        self.cfg = cfg
        self._centre = None  # [3] median of the Gaussian centres when training started

    def _means(self, pl_module):
        store = getattr(pl_module, "store", None)
        means = store.params.get("means") if store is not None else None
        return means.detach() if means is not None and means.ndim == 2 and means.shape[1] == 3 else None

    def on_train_start(self, trainer, pl_module) -> None:
        means = self._means(pl_module)
        if means is not None and means.numel() and torch.isfinite(means).all():
            self._centre = means.median(dim=0).values

    def _escaped(self, pl_module) -> float:
        """Fraction of Gaussians farther than ESCAPE_FACTOR scene scales from the start centroid."""
        means = self._means(pl_module)
        if self._centre is None or means is None or not means.numel():
            return 0.0
        radius = ESCAPE_FACTOR * float(getattr(pl_module, "scene_scale", 1.0))
        sample = means[:: max(1, means.shape[0] // ESCAPE_SAMPLE)]
        return float(((sample - self._centre.to(sample.device)).norm(dim=-1) > radius).float().mean())

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = int(trainer.global_step)
        loss = outputs["loss"] if isinstance(outputs, dict) else outputs
        metrics = [(k.split("/", 1)[1], v) for k, v in trainer.callback_metrics.items()
                   if k.startswith("train/") and torch.is_tensor(v) and v.numel() == 1]
        params = list(pl_module.named_parameters())
        losses = [loss] if torch.is_tensor(loss) else []
        flags = _finite_flags([v for _, v in metrics] + losses + [p for _, p in params])
        bad_terms = sorted(k for (k, _), ok in zip(metrics, flags) if not ok)
        loss_bad = bool(losses) and not flags[len(metrics)]
        bad_params = [n for (n, _), ok in zip(params, flags[len(metrics) + len(losses):]) if not ok]
        escaped = 0.0 if (loss_bad or bad_terms or bad_params) else self._escaped(pl_module)
        if not (loss_bad or bad_terms or bad_params or escaped > 0.5):
            return
        parts = [f"training diverged at step {step}"]
        if escaped > 0.5:
            parts.append(f"{100 * escaped:.0f}% of the Gaussians moved more than {ESCAPE_FACTOR:g} scene "
                         "scales away from the scene (loss and parameters still finite)")
        terms = [t for t in bad_terms if t not in ("loss", "psnr")]
        if terms:
            parts.append(f"non-finite loss terms: {', '.join(terms)}")
        elif loss_bad or bad_terms:
            parts.append("the weighted total loss is non-finite while every term is finite (a loss weight "
                         "too large for float32?)")
        if bad_params:
            short = [n.replace("store.params.", "") for n in bad_params]
            parts.append(f"non-finite parameters: {', '.join(short[:8])}" + (" ..." if len(short) > 8 else ""))
        raise DivergenceError(
            "; ".join(parts) + ". Most likely keys (lower the largest): "
            + ", ".join(likely_keys(self.cfg, terms, lrs_first=escaped > 0.5)) + ". No metrics were written; "
            "checkpoints/last.ckpt (if any) is from before the divergence.")

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        try:
            checkpoint[CONFIG_KEY] = resolved_dict(self.cfg)
        except Exception:  # an unresolvable value must not stop a checkpoint from being saved
            pass
