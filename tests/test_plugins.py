"""A new base and a new head are one module plus one yaml each: no edit elsewhere in psplat.

The toy plugins live in tests/plugins/ (toy.py and conf/{base,head}/toy.yaml); Hydra finds
their yaml through `hydra.searchpath`, exactly as a user's own config folder would be found.
"""

import json
from pathlib import Path

from hydra import compose, initialize_config_dir

from psplat.ply import read_gaussian_ply
from psplat.run import train

CONF = Path(__file__).resolve().parents[1] / "conf"
PLUGIN_CONF = Path(__file__).resolve().parent / "plugins" / "conf"


def test_toy_base_and_toy_head_train_evaluate_and_export(tmp_path):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[
            f"hydra.searchpath=[file://{PLUGIN_CONF}]", "base=toy", "head=toy", "+loss.weights.brightness=1.0",
            # the tiny scene of test_training.py, from the same session cache
            "data.synthetic.width=48", "data.synthetic.height=36", "data.synthetic.num_frames=15",
            f"data.cache_dir={tmp_path.parent / 'scene_cache'}", f"output_dir={tmp_path / 'run'}", "logger=none",
            "trainer.progress_bar=false", "data.init.max_points=800", "trainer.max_steps=6",
            "trainer.val_every=6", "trainer.checkpoint_every=6", "densify=none"])
    assert cfg.base.params._target_ == "tests.plugins.toy.IsotropicGaussians"
    metrics = train(cfg)
    run = tmp_path / "run"
    assert json.loads((run / "metrics.json").read_text())["train/steps"] == 6
    assert "test/pq" not in metrics  # no semantic + instance head: no panoptic scores
    ply = read_gaussian_ply(run / "point_cloud.ply")
    assert "bright" in ply and len(ply["x"]) == metrics["gaussians/count"]  # the toy head's label reached the export
    # the toy head's loss was weighted and logged like any other term
    from psplat.run import build_criterion

    assert build_criterion(cfg).weights["brightness"] == 1.0
