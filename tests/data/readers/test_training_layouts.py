"""A short training run on each layout's fixture completes and evaluates (ground truth read
through the layout's own reader); depth-free runs start from sparse or random points."""

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from psplat.train.job import train

CONF = Path(__file__).resolve().parents[3] / "conf"


def _cfg(tmp_path, kind, root, *overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=[
            "experiment=fast", f"data={kind}", f"data.root={root}", "data.image_size=null",
            f"output_dir={tmp_path / 'run'}", "logger=none", "trainer.progress_bar=false",
            "data.init.max_points=2000", "trainer.max_steps=4", "trainer.val_every=4",
            "trainer.checkpoint_every=4", "base.densify.refine_start_iter=2",
            "base.densify.refine_every=4", "trainer.num_threads=1", *overrides])


RUNS = {
    "panoptic_lifting": ("panoptic_lifting", []),
    "colmap": ("colmap", []),
    "nerfstudio": ("nerfstudio", []),
    "scannetpp_iphone": ("scannetpp", ["data.sensor=iphone"]),
    "scannetpp_dslr": ("scannetpp", ["data.sensor=dslr"]),  # no depth: COLMAP points
    "nerfstudio_no_depth": ("nerfstudio", ["data.use_depth=false"]),  # random in the cameras' box
}


@pytest.mark.parametrize("run", list(RUNS))
def test_short_training_run_completes_and_evaluates(layouts, tmp_path, run, caplog):
    kind, extra = RUNS[run]
    fixture = run.replace("_no_depth", "")
    root = layouts[fixture][0]
    metrics = train(_cfg(tmp_path, kind, root, *extra))
    saved = json.loads((tmp_path / "run" / "metrics.json").read_text())
    for key in ("test/psnr", "test/pq", "test/miou", "pseudo/pq"):
        assert key in saved and saved[key] == pytest.approx(metrics[key])
    assert saved["train/steps"] == 4
    if "no_depth" in run or run == "scannetpp_dslr":
        assert any("no depth in this scene" in r.getMessage() for r in caplog.records)
