"""A tiny trained run folder of the embedded scene (8 steps), for tests of the evaluation rules."""

from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

CONF = Path(__file__).resolve().parents[2] / "conf"


def train_tiny_run(tmp_path: Path, *overrides: str) -> tuple[Path, dict]:
    """-> (run folder tmp_path/run, its metrics); `overrides` are extra config overrides (eval.*)."""
    from psplat.train.job import train

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[
            "experiment=fast", "data.synthetic.width=48", "data.synthetic.height=36",
            "data.synthetic.num_frames=15", f"data.cache_dir={tmp_path / 'scene_cache'}",
            f"output_dir={tmp_path / 'run'}", "logger=none", "trainer.progress_bar=false",
            "data.init.max_points=3000", "trainer.max_steps=8", "trainer.val_every=8",
            "trainer.checkpoint_every=8", *overrides])
    metrics = train(cfg)
    run = tmp_path / "run"
    (run / ".hydra").mkdir(exist_ok=True)
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")  # what Hydra writes (compose() does not)
    return run, metrics
