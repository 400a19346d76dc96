"""Logger conventions: W&B settings from the config, else WANDB_MODE / WANDB_PROJECT /
WANDB_ENTITY, else offline / psplat; logger=tensorboard writes TensorBoard event files through
Lightning's TensorBoardLogger, and names the extra when tensorboard is missing."""

import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from lightning.pytorch.loggers import TensorBoardLogger, WandbLogger

from psplat.errors import MissingExtraError
from psplat.train.job import build_logger, train
from psplat.train.loggers import wandb_settings

CONF = Path(__file__).resolve().parents[1] / "conf"
ENV = ("WANDB_MODE", "WANDB_PROJECT", "WANDB_ENTITY")


def _compose(*overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


@pytest.fixture
def clean_env(monkeypatch):
    for k in ENV:
        monkeypatch.delenv(k, raising=False)
    return monkeypatch


def test_wandb_defaults_without_config_or_environment(clean_env):
    assert wandb_settings() == {"mode": "offline", "project": "psplat", "entity": None}


def test_wandb_environment_fills_what_the_config_leaves_out(clean_env):
    clean_env.setenv("WANDB_MODE", "disabled")
    clean_env.setenv("WANDB_PROJECT", "rooms")
    clean_env.setenv("WANDB_ENTITY", "lab")
    assert wandb_settings() == {"mode": "disabled", "project": "rooms", "entity": "lab"}
    # a value given in the config wins over the environment
    assert wandb_settings(mode="offline", project="mine") == {"mode": "offline", "project": "mine", "entity": "lab"}
    clean_env.setenv("WANDB_PROJECT", "")  # an empty variable counts as unset
    assert wandb_settings()["project"] == "psplat"


def test_wandb_logger_built_from_the_yaml_reads_the_environment(clean_env, tmp_path):
    clean_env.setenv("WANDB_MODE", "offline")
    clean_env.setenv("WANDB_PROJECT", "from-env")
    logger = build_logger(_compose("logger=wandb"), tmp_path)
    assert isinstance(logger, WandbLogger)
    init = logger._wandb_init  # what wandb.init will get (the run starts lazily)
    assert init["project"] == "from-env" and init["mode"] == "offline"
    logger = build_logger(_compose("logger=wandb", "logger.project=given"), tmp_path)
    assert logger._wandb_init["project"] == "given"


def test_tensorboard_option_builds_lightnings_logger(tmp_path):
    pytest.importorskip("tensorboard")
    logger = build_logger(_compose("logger=tensorboard"), tmp_path)
    assert isinstance(logger, TensorBoardLogger)
    assert Path(logger.log_dir).parent == tmp_path / "tensorboard"


def test_tensorboard_missing_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboard", None)
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    monkeypatch.setattr("importlib.util.find_spec", lambda name, *a: None)
    with pytest.raises(MissingExtraError, match="logger=tensorboard") as e:
        build_logger(_compose("logger=tensorboard"), tmp_path)
    assert e.value.hint == "pip install 'psplat[tensorboard]'"


def test_a_tiny_run_writes_tensorboard_events(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = _compose("data.synthetic.width=48", "data.synthetic.height=36", "data.synthetic.num_frames=15",
                   f"data.cache_dir={tmp_path / 'cache'}", f"output_dir={tmp_path / 'run'}", "logger=tensorboard",
                   "trainer.progress_bar=false", "trainer.max_steps=4", "trainer.val_every=2", "trainer.log_every=1",
                   "trainer.num_threads=1", "data.init.max_points=2000")
    train(cfg)
    versions = list((tmp_path / "run" / "tensorboard").glob("version_*"))
    assert len(versions) == 1 and (versions[0] / "hparams.yaml").is_file()
    events = EventAccumulator(str(versions[0]))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train/loss", "val/psnr", "test/psnr"} <= tags, tags
