"""The evaluation's typed config: its defaults are conf/eval's, bad values name the key; the seed reaches the heads."""

from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir

from psplat.eval.config import EvalConfig

CONF = Path(__file__).resolve().parents[1] / "conf"


def test_code_defaults_equal_conf_eval():
    raw = yaml.safe_load((CONF / "eval" / "default.yaml").read_text())
    assert EvalConfig.from_mapping(raw) == EvalConfig()


@pytest.mark.parametrize("opts, key", [({"fusion": "vote"}, "eval.fusion"), ({"protocol": "train"}, "eval.protocol"),
                                       ({"robust_threshold": 1.5}, "eval.robust_threshold"),
                                       ({"panel_frames": -1}, "eval.panel_frames"), ({"fusoin": "pixel"}, "fusoin"),
                                       ({"gaussian_grouping": 1.0}, "eval.gaussian_grouping"),
                                       ({"grouping_small_object_affinity": 0.0}, "eval.grouping_small_object_affinity")])
def test_bad_values_name_the_key(opts, key):
    with pytest.raises(ValueError, match=key):
        EvalConfig.from_mapping(opts)


def test_protocol_picks_the_scored_frames_and_image_size_is_typed():
    scene = SimpleNamespace(test_ids=[2, 7], num_frames=10)
    assert EvalConfig().frame_ids(scene) == [2, 7]
    assert EvalConfig(protocol="all").frame_ids(scene) == list(range(10))
    assert EvalConfig.from_mapping({}, image_size=[320, 240]).image_size == (320, 240)


def test_semantic_features_follow_the_run_seed():
    from psplat.heads.panoptic import semantic_head

    scene = SimpleNamespace(classes=SimpleNamespace(num_classes=5))
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["head.semantic_dim=4", "head.semantic_hidden=8",
                                                      "head.class_prior_power=0"])  # no masks here
    opts = {k: v for k, v in cfg.head.items() if k not in ("name", "parts")}
    pts = torch.zeros(6, 3)
    f0 = semantic_head(scene=scene, seed=0, options=opts, loss=cfg.loss).init_params(pts)["sem_feat"].value
    f1 = semantic_head(scene=scene, seed=1, options=opts, loss=cfg.loss).init_params(pts)["sem_feat"].value
    assert not torch.equal(f0, f1)
    # seed 0 keeps the features the head drew before it took the seed (generator seed 1)
    assert torch.equal(f0, torch.randn(6, 4, generator=torch.Generator().manual_seed(1)) * 0.1)
