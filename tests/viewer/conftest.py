"""One short trained run of the embedded scene, shared by every viewer / edit / export test."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

CONF = Path(__file__).resolve().parents[2] / "conf"
# Small enough to train in ~15 s on one core, large enough that objects are learnt.
OVERRIDES = ["data.synthetic.width=64", "data.synthetic.height=48", "data.synthetic.num_frames=30",
             "trainer=fast", "trainer.max_steps=300", "trainer.val_every=300",
             "trainer.checkpoint_every=300", "trainer.num_threads=1", "trainer.progress_bar=false",
             "logger=none", "data.init.max_points=4000", "base.densify.refine_start_iter=100",
             "base.densify.refine_every=100", "head.num_queries=12"]


def train_small_run(out: Path, cache: Path, *extra: str) -> Path:
    from psplat.train.job import train

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[*OVERRIDES, f"data.cache_dir={cache}",
                                                      f"output_dir={out}", *extra])
    train(cfg)
    # Hydra writes this for `python train.py`; compose() does not, and load_run reads it.
    (out / ".hydra").mkdir(exist_ok=True)
    OmegaConf.save(cfg, out / ".hydra" / "config.yaml")
    return out


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("viewer_run")
    return train_small_run(base / "run", base / "scenes")


@pytest.fixture(scope="session")
def loaded_run(trained_run):
    from psplat.tools.run_folder import load_run

    return load_run(trained_run)
