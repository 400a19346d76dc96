"""A new base, head, rasterizer and reader are one module plus one yaml each: no edit elsewhere.

The toy plugins live in tests/plugins/ (toy.py: base + head, toy_rasterizer.py, toy_reader.py,
and conf/{base,head,rasterizer,data}/toy.yaml); Hydra finds their yaml through
`hydra.searchpath`, exactly as a user's own config folder would be found.
"""

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from psplat.core.ply import read_gaussian_ply
from psplat.train.job import build_criterion, load_scene_from_config, train

CONF = Path(__file__).resolve().parents[1] / "conf"
PLUGIN_CONF = Path(__file__).resolve().parent / "plugins" / "conf"


def _compose(tmp_path, overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=[
            f"hydra.searchpath=[file://{PLUGIN_CONF}]",
            # the tiny scene of test_training.py, from the same session cache
            "data.synthetic.width=48", "data.synthetic.height=36", "data.synthetic.num_frames=15",
            f"data.cache_dir={tmp_path.parent / 'scene_cache'}", f"output_dir={tmp_path / 'run'}", "logger=none",
            "trainer.progress_bar=false", "data.init.max_points=800", "trainer.max_steps=6",
            "trainer.val_every=6", "trainer.checkpoint_every=6", "densify=none", *overrides])


def test_toy_base_head_rasterizer_and_reader_train_evaluate_and_export(tmp_path):
    from tests.plugins.toy_rasterizer import CountingRasterizer

    # loss.weights.warp=0: the toy head has no semantic channels for the default warp term
    cfg = _compose(tmp_path, ["base=toy", "head=toy", "rasterizer=toy", "data=toy",
                              "+loss.weights.brightness=1.0", "loss.weights.warp=0"])
    assert cfg.base.params._target_ == "tests.plugins.toy.IsotropicGaussians"
    # the toy reader read the scene: every 2nd training frame of the synthetic room
    full = load_scene_from_config(_compose(tmp_path, []))
    toy = load_scene_from_config(cfg)
    assert toy.train_ids == full.train_ids[::2] and toy.test_ids == full.test_ids
    before = CountingRasterizer.renders
    metrics = train(cfg)
    assert CountingRasterizer.renders - before >= 6  # every training step rendered through it
    run = tmp_path / "run"
    assert json.loads((run / "metrics.json").read_text())["train/steps"] == 6
    assert "test/pq" not in metrics  # no semantic + instance head: no panoptic scores
    ply = read_gaussian_ply(run / "point_cloud.ply")
    assert "bright" in ply and len(ply["x"]) == metrics["gaussians/count"]  # the toy head's label reached the export
    # the toy head's loss was weighted and logged like any other term
    assert build_criterion(cfg).weights["brightness"] == 1.0


def test_a_toy_rasterizer_that_cannot_draw_the_base_fails_at_start(tmp_path):
    from psplat.train.job import build_geometry

    with pytest.raises(ValueError, match=r"rasterizer=toy draws \['3dgs'\] primitives, not '2dgs'"):
        build_geometry(_compose(tmp_path, ["base=2dgs", "rasterizer=toy"]))


def test_a_bad_target_names_the_key_and_the_dotted_path(tmp_path):
    cfg = _compose(tmp_path, ["data=toy", "data.reader._target_=tests.plugins.toy_reader.nope"])
    with pytest.raises(ImportError, match=r"data\.reader: cannot resolve _target_ tests\.plugins\.toy_reader\.nope"):
        load_scene_from_config(cfg)
    from psplat.train.job import build_densifier

    cfg = _compose(tmp_path, ["densify=default", "base.densify._target_=nowhere.Densifier"])
    with pytest.raises(ImportError, match=r"base\.densify: cannot resolve _target_ nowhere\.Densifier"):
        build_densifier(cfg)


def test_an_unknown_option_lists_the_groups_options(tmp_path):
    from hydra.errors import MissingConfigException

    with pytest.raises(MissingConfigException) as err:
        _compose(tmp_path, ["data=nope"])
    assert "synthetic" in str(err.value) and "colmap" in str(err.value) and "toy" in str(err.value)


def test_segmenters_of_the_masks_command_are_chosen_by_target_too():
    from psplat.masks.cli import compose_config
    from psplat.masks.mask2former import Mask2FormerScanNet
    from psplat.masks.run import segmenter_class

    assert segmenter_class(compose_config(["scene=x", "segmenter=mask2former"])) is Mask2FormerScanNet
    with pytest.raises(ImportError, match=r"segmenter: cannot resolve _target_ mine\.Segmenter"):
        segmenter_class(compose_config(["scene=x", "segmenter._target_=mine.Segmenter"]))
