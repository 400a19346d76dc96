"""Checkpoints that survive a failed save, and `resume=` checked before Lightning reads it.

`AtomicCheckpointIO` writes beside the old checkpoint and renames; `check_resume(cfg, module)`
reads a `resume=` checkpoint (weights only) and compares it with this run's configuration (the
resolved config each checkpoint keeps under CONFIG_KEY) and the module's tensor shapes.
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path

import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO
from omegaconf import DictConfig

log = logging.getLogger("psplat")

from psplat.train.config_checks import LR_KEY, flat_keys, resolved_dict

CONFIG_KEY = "psplat_config"  # where checkpoints keep the resolved config of their run
# Settings a resumed run may change freely (where it writes, how long, how it logs).
_RUN_ONLY = ("resume", "output_dir", "experiment_name", "optimized_metric", "trainer.max_steps",
             "trainer.num_threads", "trainer.progress_bar", "trainer.val_every", "trainer.log_every",
             "trainer.checkpoint_every", "trainer.accelerator", "data.cache_dir", "data.val_frames")


class CheckpointError(RuntimeError):
    """A `resume=` checkpoint is unreadable or was written by another configuration."""


class AtomicCheckpointIO(TorchCheckpointIO):
    """Writes a checkpoint to a temporary file beside it, then renames it over the old one, so a
    failed save (disk full, killed process) leaves the previous checkpoint intact."""

    def save_checkpoint(self, checkpoint: dict, path, storage_options=None) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                torch.save(checkpoint, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except OSError as e:
            Path(tmp).unlink(missing_ok=True)
            kept = f"the previous {path.name} is kept intact" if path.exists() else "no earlier checkpoint exists"
            raise OSError(e.errno, f"{path}: could not save the checkpoint ({e.strerror or e}); {kept}") from e
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def read_checkpoint(path: str | Path) -> dict:
    """Load a Lightning checkpoint's contents (tensors and plain containers only)."""
    path = Path(path)
    hint = "it is not a psplat checkpoint of this configuration (expected <run>/checkpoints/last.ckpt)"
    if not path.exists():
        raise CheckpointError(f"resume={path}: checkpoint not found")
    if not path.is_file():
        raise CheckpointError(f"resume={path}: is a folder, expected a .ckpt file; {hint}")
    if path.stat().st_size == 0:
        raise CheckpointError(f"resume={path}: the checkpoint file is empty (an interrupted save?); {hint}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated zip, random bytes, an old pickle: all mean "not readable"
        raise CheckpointError(f"resume={path}: unreadable checkpoint ({type(e).__name__}: "
                              f"{str(e).splitlines()[0][:200]}); the file is corrupt or truncated, "
                              f"or {hint}") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "global_step" not in ckpt:
        raise CheckpointError(f"resume={path}: the file holds no Lightning training state "
                              f"(no state_dict / global_step); {hint}")
    return ckpt


def _config_differences(saved: dict, cfg: DictConfig) -> list[str]:
    """'key: checkpoint X, this run Y' for every setting that differs (run-only keys ignored)."""
    old, new = flat_keys(saved), flat_keys(resolved_dict(cfg))
    diffs = []
    for key in sorted(set(old) | set(new)):
        if any(key == r or key.startswith(r + ".") for r in _RUN_ONLY) or key.startswith("logger."):
            continue
        a, b = old.get(key, "<unset>"), new.get(key, "<unset>")
        if a != b:
            diffs.append(f"{key}: checkpoint {a!r}, this run {b!r}")
    return diffs


def _shape_mismatches(state: dict, module) -> list[str]:
    """Tensors whose shape differs (per-Gaussian tensors: all but the first axis, which
    densification changes), plus missing / unexpected entries."""
    own = module.state_dict()
    out = []
    for k in sorted(set(own) | set(state)):
        if k not in state:
            out.append(f"{k} missing from the checkpoint")
        elif k not in own:
            out.append(f"{k} in the checkpoint but not in this model")
        else:
            a, b = tuple(state[k].shape), tuple(own[k].shape)
            if k.startswith("store.params."):
                a, b = a[1:], b[1:]
            if a != b:
                out.append(f"{k}: checkpoint {tuple(state[k].shape)}, this model {tuple(own[k].shape)}")
    return out


def check_resume(cfg: DictConfig, module) -> None:
    """Before `trainer.fit(ckpt_path=resume)`: the file must be a readable checkpoint whose
    tensors fit this model, and no learning rate may differ (Lightning restores the optimizers'
    learning rates from the checkpoint, so a change would silently not apply).  Other changed
    settings that still fit (e.g. a loss weight) are logged; the error names what differs."""
    if not cfg.get("resume"):
        return
    path = Path(cfg.resume)
    ckpt = read_checkpoint(path)
    diffs = _config_differences(ckpt[CONFIG_KEY], cfg) if isinstance(ckpt.get(CONFIG_KEY), dict) else None
    shapes = _shape_mismatches(ckpt["state_dict"], module)
    if shapes:
        said = ("settings that differ: " + "; ".join(diffs)) if diffs else (
            "the checkpoint stores no config to compare" if diffs is None else "no setting differs")
        raise CheckpointError(f"resume={path}: not a checkpoint of this configuration ({said}). "
                              f"Tensors that do not fit: {'; '.join(shapes[:6])}. Resume with the "
                              "checkpoint's settings, or start a new run without resume=")
    lr_diffs = [d for d in diffs or [] if LR_KEY.search(d.split(":", 1)[0].rsplit(".", 1)[-1])]
    if lr_diffs:
        raise CheckpointError(f"resume={path}: learning rates differ from the checkpoint's ({'; '.join(lr_diffs)}), "
                              "but a resumed run restores them from the checkpoint's optimizer state, so the "
                              "change would not apply. Resume with the checkpoint's values, or start a new run "
                              "without resume= to train with the new ones")
    if diffs:
        log.warning("resume=%s: settings changed since the checkpoint: %s", path, "; ".join(diffs))
