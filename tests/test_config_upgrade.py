"""Run folders saved with an older config layout still build (psplat.tools.config_upgrade)."""

from pathlib import Path

import pytest
from omegaconf import OmegaConf

from psplat.heads.panoptic import PanopticOptions
from psplat.tools.config_upgrade import is_legacy, upgrade

LEGACY = Path(__file__).resolve().parent / "fixtures" / "legacy_run_config.yaml"  # layout 0
V1 = Path(__file__).resolve().parent / "fixtures" / "v1_run_config.yaml"  # layout 1


def test_legacy_run_config_builds_the_same_parts():
    from psplat.train.job import build_geometry, eval_config_of

    old = OmegaConf.load(LEGACY)
    assert is_legacy(old) and "_target_" not in old.base.params
    new = upgrade(old)
    assert not is_legacy(new) and is_legacy(old)  # a copy: the loaded config is untouched
    base, rast = build_geometry(new)  # the builders take today's layout only
    assert type(base).__name__ == "Gaussian3D" and base.init_scale == old.base.params.init_scale
    assert type(rast).__name__ == "TorchRasterizer"
    # the old run's own head options reach today's head factories, which read them from the head node
    assert set(new.head.parts) == {"semantic", "instance"}
    assert all(set(part) == {"_target_"} for part in new.head.parts.values())
    opts = PanopticOptions.from_mapping(new.head)
    assert opts.num_queries == old.head.num_queries == 24 and opts.query_init == old.head.query_init
    assert opts.blend == old.head.blend and opts.semantic_dim == old.head.semantic_dim
    assert eval_config_of(new).fusion == old.head.fusion
    # loss keys added since (today's heads interpolate some) take today's values; saved ones stay
    from psplat.tools.config_upgrade import CONF, _missing_keys

    today = OmegaConf.to_container(OmegaConf.load(CONF / "loss" / "default.yaml"))
    assert _missing_keys(old.loss, today) and not _missing_keys(new.loss, today)
    assert all(new.loss.weights[k] == v for k, v in old.loss.weights.items())


def test_a_current_config_is_returned_as_is():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        cfg = compose(config_name="train")
    assert upgrade(cfg) is cfg


def test_a_data_node_saved_with_kind_gets_todays_reader():
    """Runs saved before readers were `_target_` plugins have data.kind and no data.reader."""
    from psplat.tools.config_upgrade import is_legacy_data, upgrade_data

    old = OmegaConf.create({"kind": "colmap", "root": "/scan", "image_size": [64, 48], "images_dir": "rgb"})
    new = upgrade_data(old)
    assert is_legacy_data(old) and not is_legacy_data(new) and "reader" not in old  # a copy
    assert new.reader._target_ == "psplat.data.readers.colmap.read" and new.name == "colmap" and "kind" not in new
    assert new.images_dir == "rgb" and list(new.image_size) == [64, 48]  # the old run's values kept
    assert upgrade_data(new) is new


def test_legacy_run_folder_reads_its_scene_and_densifier(tmp_path):
    """The legacy fixture (data.kind: synthetic, base.densify without _target_) reads the same
    scene as today's config and builds the densifier with the values it saved."""
    from psplat.bases.densify import Densifier
    from psplat.train.job import build_densifier, load_scene_from_config

    old = OmegaConf.load(LEGACY)
    assert "reader" not in old.data and "_target_" not in old.base.densify
    old.data.cache_dir = str(tmp_path)
    old.data.synthetic.update({"width": 48, "height": 36, "num_frames": 15})  # a tiny room, quickly made
    scene = load_scene_from_config(upgrade(old))
    assert scene.num_frames == 15 and (scene.root / "classes.json").is_file()
    dens = build_densifier(upgrade(old))
    assert isinstance(dens, Densifier) and dens.strategy.refine_stop_iter == old.base.densify.refine_stop_iter == 1500
    assert dens.strategy.max_gaussians == 40000


def test_a_layout_1_run_gets_the_mask_repair_group_with_its_own_values():
    from psplat.tools.config_upgrade import CONFIG_VERSION, MASK_REPAIR_KEYS, version_of

    old = OmegaConf.load(V1)
    assert version_of(old) == 1 and "mask_repair" not in old
    new = upgrade(old)
    assert version_of(new) == CONFIG_VERSION == new.config_version and "mask_repair" not in old  # a copy
    assert not any(str(k).startswith("mask_") for k in new.data)
    for was, now in MASK_REPAIR_KEYS.items():
        assert new.mask_repair[now] == old.data[was], was
    assert upgrade(new) is new
    # layout 1 kept merge_split_queries beside the grouping, where it never applied
    assert old.eval.merge_split_queries == 0.7 and old.eval.gaussian_grouping is not None
    assert new.eval.merge_split_queries is None


def test_a_layout_0_run_did_not_repair_its_masks_and_still_does_not():
    """The repair's keys did not exist when a layout-0 run trained: every check stays off."""
    new = upgrade(OmegaConf.load(LEGACY))
    assert [new.mask_repair[k] for k in ("depth_tol", "segment_vote", "segment_split", "view_vote")] == [None] * 4


def test_moved_targets_are_renamed_and_a_newer_layout_is_refused():
    from psplat.tools.config_upgrade import CONFIG_VERSION

    old = OmegaConf.load(V1)
    old.logger = {"_target_": "psplat.loggers.csv_logger"}
    assert upgrade(old).logger._target_ == "psplat.train.loggers.csv_logger"
    old.config_version = CONFIG_VERSION + 1
    with pytest.raises(ValueError, match="newer than this psplat"):
        upgrade(old)


def test_a_layout_1_head_reads_its_options_from_the_head_node():
    old = OmegaConf.load(V1)
    assert OmegaConf.to_container(old.head.parts.semantic)["blend"] == "${...blend}"  # layout 1 repeated options
    new = upgrade(old)
    assert all(set(part) == {"_target_"} for part in new.head.parts.values())
    assert PanopticOptions.from_mapping(new.head).blend == old.head.blend
