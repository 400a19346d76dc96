"""conf/mask_repair: one place for the repair's options, read and checked by MaskRepairConfig,
reaching every data layout; repair() runs what it switches on."""

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from psplat.conf import CONF_DIR
from psplat.mask_repair import MaskRepairConfig, repair

DEFAULT = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "mask_repair" / "default.yaml"))


def _compose(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


def test_every_data_layout_gets_the_repair_and_no_layout_restates_it():
    for path in sorted((CONF_DIR / "data").glob("*.yaml")):
        assert not any(str(k).startswith("mask_") for k in OmegaConf.load(path)), path.name
        cfg = _compose(f"data={path.stem}", "data.root=/somewhere")
        assert OmegaConf.to_container(cfg.mask_repair) == DEFAULT, path.name


def test_none_switches_every_check_off_and_keeps_the_rest():
    cfg = MaskRepairConfig.from_mapping(_compose("mask_repair=none").mask_repair)
    assert (cfg.depth_tol, cfg.segment_vote, cfg.segment_split, cfg.view_vote) == (None,) * 4
    assert cfg.vote_depth_tol == DEFAULT["vote_depth_tol"] and cfg == MaskRepairConfig.off()


def test_bad_values_and_keys_name_the_key():
    with pytest.raises(ValueError, match="mask_repair.segment_vote must be an integer, got 'sixteen'"):
        MaskRepairConfig.from_mapping({**DEFAULT, "segment_vote": "sixteen"})
    with pytest.raises(ValueError, match="mask_repair.segment_vote must be an integer, got 16.5"):
        MaskRepairConfig.from_mapping({**DEFAULT, "segment_vote": 16.5})
    with pytest.raises(ValueError, match="mask_repair.vote_depth_tol cannot be null"):
        MaskRepairConfig.from_mapping({**DEFAULT, "vote_depth_tol": None})
    with pytest.raises(ValueError, match=r"unknown mask_repair option\(s\) \['segment_votes'\]"):
        MaskRepairConfig.from_mapping({**DEFAULT, "segment_votes": 3})
    missing = dict(DEFAULT)
    del missing["depth_window"]
    with pytest.raises(ValueError, match=r"mask_repair is missing \['depth_window'\]"):
        MaskRepairConfig.from_mapping(missing)
    assert MaskRepairConfig.from_mapping({**DEFAULT, "segment_vote": 16.0}).segment_vote == 16


class _NoDepthScene:
    has_depth = False


def test_a_scene_without_depth_runs_no_check(caplog):
    caplog.set_level("INFO", logger="psplat")
    assert repair(_NoDepthScene(), DEFAULT) == {}
    said = " ".join(r.getMessage() for r in caplog.records)
    for key in ("depth_tol", "segment_vote", "segment_split"):
        assert f"mask_repair.{key}=" in said and "no depth" in said
