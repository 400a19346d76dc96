"""Run-level safety: config validation, the divergence guard, checkpoints and the run folder.

What a run does with these (see `psplat.train.job.train`):
  * `validate_config(cfg)` first: learning rates, loss weights, head.temperature, head.num_queries,
    trainer.max_steps / num_threads / *_every must be numbers in range, or the key is named.
  * `prepare_run_dir(run_dir)`: the folder must be writable; results an earlier run left there
    (metrics.json, predictions/, renders/, panels/, point_cloud.ply) are removed first, so a
    crash never leaves another run's numbers looking like this one's.
  * `check_scene(cfg, scene)`: what the scene must hold for the configured heads.
  * `check_resume(cfg, module)`: a `resume=` checkpoint is read (weights only) and compared with
    this configuration before Lightning touches it.
  * `trainer_extras(cfg)`: the `DivergenceGuard` callback and the atomic checkpoint writer.
  * `write_metrics(run_dir, metrics)`: metrics.json written atomically, as the last step.

Divergence: a non-finite loss term or parameter, or most Gaussians flung far out of the scene
(more than ESCAPE_FACTOR x the scene scale from where they started: a huge means learning rate
does this with every value still finite), stops training at the end of that step with
`DivergenceError` (exit code 1 from train.py) naming the step, the non-finite terms and the
config keys most likely responsible.  No metrics.json is written.  `checkpoints/last.ckpt` is
then the last periodic checkpoint (every trainer.checkpoint_every steps) *before* the divergence:
Lightning runs checkpointing after this callback, so a checkpoint of non-finite parameters is
never written.  It is a checkpoint of the diverging settings, for inspection or to resume with
other loss weights (those apply on resume).  Learning rates are part of its optimizer state and
would come back with it, so `resume=` with changed learning rates is refused: after a
learning-rate divergence, start a new run (no resume=) with the lower rate.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.experimental.callback import Callback as HydraCallback
from lightning.pytorch.plugins.io import TorchCheckpointIO
from omegaconf import DictConfig, OmegaConf

from psplat.data.checks import SceneFormatError, check_classes_for_instances

log = logging.getLogger("psplat")

# Files and folders only a finished run writes; a new run into the same folder clears them.
RESULT_FILES = ("metrics.json", "point_cloud.ply")
RESULT_DIRS = ("predictions", "renders", "panels")
CONFIG_KEY = "psplat_config"  # where checkpoints keep the resolved config of their run
# Half the Gaussians this many scene scales from their starting centroid = they left the scene
# (a real scene keeps nearly all within a few scales; lr_means=1e6 sends them ~1e6 scales away).
ESCAPE_FACTOR = 100.0
_LR_KEY = re.compile(r"(^lr$|^lr_|_lr$)")
# Settings a resumed run may change freely (where it writes, how long, how it logs).
_RUN_ONLY = ("resume", "output_dir", "experiment_name", "optimized_metric", "trainer.max_steps",
             "trainer.num_threads", "trainer.progress_bar", "trainer.val_every", "trainer.log_every",
             "trainer.checkpoint_every", "trainer.accelerator", "data.cache_dir", "data.val_frames")


class ConfigError(ValueError):
    """A config value is out of range or of the wrong type; the message names the key."""


class DivergenceError(RuntimeError):
    """Training produced a non-finite loss or parameter."""


class CheckpointError(RuntimeError):
    """A `resume=` checkpoint is unreadable or was written by another configuration."""


# ----------------------------------------------------------------------------- config values

def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    """Resolved config -> {"a.b.c": leaf}; list leaves stay whole."""
    if isinstance(node, dict):
        out = {}
        for k, v in node.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: node}


def _resolved(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key}={value!r}: expected a number")
    if not math.isfinite(value):
        raise ConfigError(f"{key}={value!r}: expected a finite number")
    return float(value)


def _integer(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{key}={value!r}: expected an integer")
    return value


def validate_config(cfg: DictConfig) -> None:
    """Reject values that would crash late, train forever or train nonsense; names the key."""
    try:
        flat = _flatten(_resolved(cfg))
    except Exception as e:  # an interpolation that does not resolve
        raise ConfigError(f"the config does not resolve: {e}") from e
    for key, value in flat.items():
        leaf = key.rsplit(".", 1)[-1]
        if _LR_KEY.search(leaf) and value is not None:
            if _number(key, value) <= 0:
                raise ConfigError(f"{key}={value}: learning rates must be > 0")
        if key.startswith("loss.weights.") and value is not None:
            if _number(key, value) < 0:
                raise ConfigError(f"{key}={value}: loss weights must be >= 0 (0 turns a term off)")
    head = flat.get("head.name")
    if head not in (None, "none"):
        if "head.temperature" in flat and _number("head.temperature", flat["head.temperature"]) <= 0:
            raise ConfigError(f"head.temperature={flat['head.temperature']}: must be > 0 (softmax of A/τ)")
        nq = flat.get("head.num_queries")
        if nq is not None and nq != "auto" and _integer("head.num_queries", nq) < 1:
            raise ConfigError(f"head.num_queries={nq}: must be an integer >= 1 or 'auto'")
    steps = _integer("trainer.max_steps", flat.get("trainer.max_steps"))
    if steps < 1:
        raise ConfigError(f"trainer.max_steps={steps}: must be >= 1 (-1, Lightning's 'no limit', "
                          "would train forever: psplat has no other stop rule)")
    if _integer("trainer.num_threads", flat.get("trainer.num_threads", 0)) < 0:
        raise ConfigError(f"trainer.num_threads={flat['trainer.num_threads']}: must be >= 0 (0 = torch's default)")
    for key in ("trainer.val_every", "trainer.log_every", "trainer.checkpoint_every"):
        if key in flat and _integer(key, flat[key]) < 1:
            raise ConfigError(f"{key}={flat[key]}: must be an integer >= 1")
    size = flat.get("data.image_size")
    if size is not None:
        if not (isinstance(size, (list, tuple)) and len(size) == 2):
            raise ConfigError(f"data.image_size={size!r}: expected [width, height] or null")
        for v in size:
            if _integer("data.image_size", v) < 1:
                raise ConfigError(f"data.image_size={size!r}: width and height must be >= 1")


def likely_keys(cfg: DictConfig, terms: list[str], lrs_first: bool = False) -> list[str]:
    """The config keys a divergence most likely comes from, with their values: every learning
    rate (largest first), and the weights of the non-finite terms (all weights when none is known)."""
    flat = _flatten(_resolved(cfg))
    lrs = [k for k in flat if _LR_KEY.search(k.rsplit(".", 1)[-1]) and flat[k] is not None]
    weights = [f"loss.weights.{t}" for t in terms if f"loss.weights.{t}" in flat]
    weights = weights or [k for k in flat if k.startswith("loss.weights.")]
    # The largest values first: a huge lr or weight is the usual culprit.
    lrs.sort(key=lambda k: -abs(float(flat[k])))
    weights.sort(key=lambda k: -abs(float(flat[k])))
    if lrs_first:  # Gaussians leaving the scene: the means' learning rate moves them
        lrs.sort(key=lambda k: "means" not in k)
    keys = lrs[:4] + weights[:3] if lrs_first else weights[:3] + lrs[:4]
    return [f"{k}={flat[k]:g}" for k in keys]


# ----------------------------------------------------------------------------- divergence guard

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
            checkpoint[CONFIG_KEY] = _resolved(self.cfg)
        except Exception:  # an unresolvable value must not stop a checkpoint from being saved
            pass


# ----------------------------------------------------------------------------- checkpoints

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
    old, new = _flatten(saved), _flatten(_resolved(cfg))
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
    lr_diffs = [d for d in diffs or [] if _LR_KEY.search(d.split(":", 1)[0].rsplit(".", 1)[-1])]
    if lr_diffs:
        raise CheckpointError(f"resume={path}: learning rates differ from the checkpoint's ({'; '.join(lr_diffs)}), "
                              "but a resumed run restores them from the checkpoint's optimizer state, so the "
                              "change would not apply. Resume with the checkpoint's values, or start a new run "
                              "without resume= to train with the new ones")
    if diffs:
        log.warning("resume=%s: settings changed since the checkpoint: %s", path, "; ".join(diffs))


# ----------------------------------------------------------------------------- the run folder

def prepare_run_dir(run_dir: str | Path) -> Path:
    """Create run_dir, check it is writable, and remove results a previous run left in it."""
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=run_dir):
            pass
    except OSError as e:
        raise PermissionError(f"run folder {run_dir} is not writable ({e.strerror or e}); choose another "
                              "with output_dir=/path (or hydra.run.dir=/path)") from None
    stale = [run_dir / n for n in RESULT_FILES if (run_dir / n).exists()]
    stale += [run_dir / n for n in RESULT_DIRS if (run_dir / n).exists()]
    if stale:
        log.warning("run folder %s holds results of an earlier run; removing %s", run_dir,
                    ", ".join(p.name for p in stale))
        for p in stale:
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    return run_dir


def write_metrics(run_dir: str | Path, metrics: dict[str, float]) -> Path:
    """metrics.json, written to a temporary file and renamed: readers never see half a file."""
    path = Path(run_dir) / "metrics.json"
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(metrics, indent=1, sort_keys=True))
    os.replace(tmp, path)
    return path


def _check_writable_dir(path: Path, key: str) -> None:
    """path (to be created) must be a folder this process can write: the nearest existing
    ancestor must be a writable folder.  Raises PermissionError naming `key` and the path."""
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        what = "is a file" if probe.exists() and not probe.is_dir() else "is not writable"
        raise PermissionError(f"{key}={path}: cannot write the run folder ({probe} {what}); choose another "
                              f"with {key}=/path")


class RunDirCheck(HydraCallback):
    """Hydra callback (conf/train.yaml `hydra.callbacks`): checks the run / sweep folder before
    Hydra opens its log file there, which otherwise fails as "Unable to configure handler 'file'"
    without the path.  Hydra turns a callback's exceptions into warnings, so this exits itself
    (SystemExit: the message on stderr, exit code 1)."""

    @staticmethod
    def _check(path, key: str) -> None:
        try:
            _check_writable_dir(Path(str(path)), key)
        except PermissionError as e:
            raise SystemExit(f"psplat: error: {e}") from None

    def on_run_start(self, config, **kwargs) -> None:
        self._check(config.hydra.run.dir, "hydra.run.dir")

    def on_multirun_start(self, config, **kwargs) -> None:
        self._check(config.hydra.sweep.dir, "hydra.sweep.dir")


# ----------------------------------------------------------------------------- scene vs config

def check_scene(cfg: DictConfig, scene) -> None:
    """What the configured heads need from the scene; raises naming classes.json / the masks."""
    head = cfg.get("head")
    if head is None or head.get("name", "none") == "none":
        return
    if not bool((scene.pseudo_semantic[scene.train_ids] > 0).any()):
        raise SceneFormatError(f"{scene.root / 'pseudo_semantic'}: every training pixel is void (class 0), "
                               "so the semantic head has nothing to learn; check the pseudo masks")
    check_classes_for_instances(scene.classes, scene.root / "classes.json")
    things = torch.as_tensor(scene.classes.thing_ids)
    if not bool(torch.isin(scene.pseudo_semantic[scene.train_ids], things).any()):
        log.warning("%s: no training pixel has a thing class; the instance head will learn nothing",
                    scene.root / "pseudo_semantic")


def trainer_extras(cfg: DictConfig) -> dict:
    """Keyword arguments for `L.Trainer`: the divergence guard and the atomic checkpoint writer."""
    return {"callbacks": [DivergenceGuard(cfg)], "plugins": [AtomicCheckpointIO()]}


__all__ = ["ConfigError", "DivergenceError", "CheckpointError", "validate_config", "DivergenceGuard",
           "AtomicCheckpointIO", "read_checkpoint", "check_resume", "prepare_run_dir", "write_metrics",
           "check_scene", "trainer_extras", "likely_keys", "RunDirCheck"]


def enable_crash_traces() -> None:
    """On SIGSEGV / SIGFPE / SIGABRT / SIGBUS / SIGILL, print every thread's Python traceback to
    stderr before the process dies (the standard library's faulthandler).

    Why: a fault inside a compiled kernel (numba, torch) kills a run with nothing but
    "Segmentation fault"; the traceback says which kernel and which step of the loop.  One
    default job was seen to die so at this stop (docs/robustness.md, "Not reached").
    """
    import faulthandler
    import sys

    if not faulthandler.is_enabled():
        faulthandler.enable(file=sys.stderr, all_threads=True)
