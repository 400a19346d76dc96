"""A run folder saved before the plugin layout still builds (psplat.config_upgrade)."""

from pathlib import Path

from omegaconf import OmegaConf

from psplat.config_upgrade import is_legacy, upgrade

LEGACY = Path(__file__).resolve().parent / "fixtures" / "legacy_run_config.yaml"


def test_legacy_run_config_builds_the_same_parts():
    from psplat.run import build_geometry, eval_config_of

    old = OmegaConf.load(LEGACY)
    assert is_legacy(old) and "_target_" not in old.base.params
    new = upgrade(old)
    assert not is_legacy(new) and is_legacy(old)  # a copy: the loaded config is untouched
    base, rast = build_geometry(old)  # the builders upgrade on their own
    assert type(base).__name__ == "Gaussian3D" and base.init_scale == old.base.params.init_scale
    assert type(rast).__name__ == "TorchRasterizer"
    parts = OmegaConf.to_container(new.head.parts, resolve=True)
    # the old run's own head options reach today's head factories
    assert parts["instance"]["num_queries"] == old.head.num_queries == 24
    assert parts["instance"]["query_init"] == old.head.query_init
    assert parts["semantic"]["blend"] == old.head.blend and parts["semantic"]["feature_dim"] == old.head.semantic_dim
    assert eval_config_of(new).fusion == old.head.fusion


def test_a_current_config_is_returned_as_is():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        cfg = compose(config_name="train")
    assert upgrade(cfg) is cfg
