"""The training loggers, built from conf/logger/<name>.yaml (Hydra `_target_`, at `logger`).

Each factory is called with the run's folder and its whole config (`run_dir=`, `cfg=`, the
run-time part) plus the yaml's options; `logger=none` has no `_target_` and trains without one.

    logger=wandb        Weights & Biases; mode / project / entity from the config when given,
                        else from WANDB_MODE / WANDB_PROJECT / WANDB_ENTITY, else offline / psplat
    logger=tensorboard  Lightning's TensorBoardLogger: <run>/tensorboard/version_*/events.* (extra:
                        pip install 'psplat[tensorboard]'); `tensorboard --logdir <run>` shows it
    logger=csv          Lightning's CSVLogger: <run>/csv/version_*/metrics.csv
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger, WandbLogger
from omegaconf import DictConfig, OmegaConf

from psplat.errors import require_module

# W&B's own defaults where neither the config nor the environment says (offline: no network).
WANDB_DEFAULTS = {"mode": "offline", "project": "psplat", "entity": None}


def run_name_and_group(cfg: DictConfig, name: str | None = None, group: str | None = None
                       ) -> tuple[str | None, str | None]:
    """W&B run name = the job's overrides; group = the experiment (runs of one sweep side by side)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        name = name or HydraConfig.get().job.override_dirname or None
    except ValueError:  # not under @hydra.main (a test composing the config)
        pass
    return name, group or cfg.get("experiment_name")


def wandb_settings(mode: str | None = None, project: str | None = None, entity: str | None = None
                   ) -> dict[str, str | None]:
    """mode / project / entity: the config's value, else W&B's environment variable
    (WANDB_MODE, WANDB_PROJECT, WANDB_ENTITY), else WANDB_DEFAULTS.  An empty variable is unset."""
    given = {"mode": mode, "project": project, "entity": entity}
    return {key: value if value is not None else (os.environ.get(f"WANDB_{key.upper()}") or WANDB_DEFAULTS[key])
            for key, value in given.items()}


def wandb_logger(*, run_dir: Path, cfg: DictConfig, project: str | None = None, mode: str | None = None,
                 entity: str | None = None, name: str | None = None, group: str | None = None):
    """Weights & Biases, offline unless configured (runs land in <run>/wandb/; `wandb sync` uploads)."""
    name, group = run_name_and_group(cfg, name, group)
    settings = wandb_settings(mode, project, entity)
    return WandbLogger(project=settings["project"], entity=settings["entity"], name=name, group=group,
                       mode=settings["mode"], save_dir=str(run_dir),
                       config=OmegaConf.to_container(cfg, resolve=True))


def tensorboard_logger(*, run_dir: Path, cfg: DictConfig, name: str = "tensorboard"):
    """Lightning's TensorBoardLogger: <run>/<name>/version_*/ (event files, hparams.yaml with the
    resolved config).  Needs tensorboard (or tensorboardX): the extra `tensorboard`."""
    if importlib.util.find_spec("tensorboardX") is None:  # Lightning writes with either one
        require_module("tensorboard", "logger=tensorboard", extra="tensorboard")
    logger = TensorBoardLogger(save_dir=str(run_dir), name=name, default_hp_metric=False)
    logger.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))
    return logger


def csv_logger(*, run_dir: Path, cfg: DictConfig, name: str = "csv"):
    """Lightning's CSV logger: <run>/<name>/version_*/metrics.csv."""
    return CSVLogger(save_dir=str(run_dir), name=name)
