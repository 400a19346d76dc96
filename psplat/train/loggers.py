"""The training loggers, built from conf/logger/<name>.yaml (Hydra `_target_`, at `logger`).

Each factory is called with the run's folder and its whole config (`run_dir=`, `cfg=`, the
run-time part) plus the yaml's options; `logger=none` has no `_target_` and trains without one.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf


def run_name_and_group(cfg: DictConfig, name: str | None = None, group: str | None = None
                       ) -> tuple[str | None, str | None]:
    """W&B run name = the job's overrides; group = the experiment (runs of one sweep side by side)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        name = name or HydraConfig.get().job.override_dirname or None
    except ValueError:  # not under @hydra.main (a test composing the config)
        pass
    return name, group or cfg.get("experiment_name")


def wandb_logger(*, run_dir: Path, cfg: DictConfig, project: str = "psplat", mode: str = "offline",
                 name: str | None = None, group: str | None = None):
    """Weights & Biases, offline by default (runs land in <run>/wandb/; `wandb sync` uploads)."""
    from lightning.pytorch.loggers import WandbLogger

    name, group = run_name_and_group(cfg, name, group)
    return WandbLogger(project=project, name=name, group=group, mode=mode, save_dir=str(run_dir),
                       config=OmegaConf.to_container(cfg, resolve=True))


def csv_logger(*, run_dir: Path, cfg: DictConfig, name: str = "csv"):
    """Lightning's CSV logger: <run>/<name>/version_*/metrics.csv."""
    from lightning.pytorch.loggers import CSVLogger

    return CSVLogger(save_dir=str(run_dir), name=name)
