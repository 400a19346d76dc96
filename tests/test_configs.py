"""Every option of every config group composes, and its parts instantiate."""

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from psplat.bases import BASES

CONF = Path(__file__).resolve().parents[1] / "conf"


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def _compose(overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


def test_defaults_compose():
    cfg = _compose([])
    assert cfg.data.kind == "synthetic" and cfg.base.name == "3dgs" and cfg.rasterizer.name == "torch"


@pytest.mark.parametrize("group", ["data", "base", "rasterizer", "head", "loss", "trainer", "logger"])
def test_every_option_composes(group):
    for option in _options(group):
        overrides = [f"{group}={option}"]
        if group == "data" and option != "synthetic":
            overrides.append("data.root=/nonexistent")
        cfg = _compose(overrides)
        assert cfg[group] is not None


def test_every_experiment_composes_with_its_sweep():
    for option in _options("experiment"):
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            cfg = compose(config_name="train", overrides=[f"experiment={option}"], return_hydra_config=True)
        assert cfg.experiment_name == option and cfg.head.name == "panoptic"
        sweep = cfg.hydra.sweeper.params
        assert sweep, f"experiment {option} sweeps nothing"
        # every swept value is itself a composable override
        for key, values in sweep.items():
            for v in str(values).split(","):
                assert _compose([f"experiment={option}", f"{key}={v}"]) is not None


def test_variants_set_the_table_rows():
    assert _compose(["head=panoptic", "variant=fb"]).head.blend == "feature"
    lbwp = _compose(["head=panoptic", "variant=lb_wp"])
    assert lbwp.head.blend == "label" and lbwp.loss.weights.warp > 0


@pytest.mark.parametrize("launcher", ["parallel", "slurm"])
def test_launcher_configs_compose(launcher):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"hydra/launcher={launcher}"], return_hydra_config=True)
    target = cfg.hydra.launcher._target_
    assert ("Joblib" if launcher == "parallel" else "Slurm") in target


def test_base_yaml_stem_is_registry_name():
    for option in _options("base"):
        cfg = _compose([f"base={option}"])
        assert cfg.base.name == option
        BASES.get(option)(**cfg.base.params)  # instantiates with its yaml params


def test_rasterizer_options_instantiate_or_fail_clearly():
    from psplat.run import build_rasterizer

    for option in _options("rasterizer"):
        cfg = _compose([f"rasterizer={option}"])
        if option == "gsplat" and not torch.cuda.is_available():
            with pytest.raises(RuntimeError, match="rasterizer=torch"):
                build_rasterizer(cfg)
        else:
            assert build_rasterizer(cfg).primitives


def test_logger_options_instantiate(tmp_path):
    from psplat.run import build_logger

    for option in _options("logger"):
        cfg = _compose([f"logger={option}"])
        logger = build_logger(cfg, tmp_path)
        assert logger is not None and (logger is False) == (option == "none")


def test_base_rasterizer_mismatch_is_a_clear_startup_error():
    from psplat.rasterizers import make_rasterizer
    from psplat.run import check_compatible

    with pytest.raises(ValueError, match="draws"):
        make_rasterizer("torch", "nerf")
    base = BASES.get("2dgs")()
    with pytest.raises(ValueError, match="base=2dgs draws '2dgs'"):
        check_compatible(base, make_rasterizer("torch", "3dgs"))
    assert "2dgs" in make_rasterizer("torch", "2dgs").primitives
