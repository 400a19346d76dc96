"""Every option of every config group composes, and its parts instantiate."""

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

CONF = Path(__file__).resolve().parents[1] / "conf"


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def _compose(overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


def test_defaults_compose():
    cfg = _compose([])
    # The defaults list is the paper's method: surfels, label blending, local attention, warp.
    assert cfg.data.name == "synthetic" and cfg.base.name == "surfel" and cfg.rasterizer.name == "torch"
    assert cfg.head.blend == "label" and cfg.head.attention == "local" and cfg.loss.weights.warp > 0
    fast = _compose(["experiment=fast"])
    assert fast.base.name == "3dgs" and fast.loss.weights.warp == 0


@pytest.mark.parametrize("group", ["data", "base", "rasterizer", "head", "loss", "trainer", "logger",
                                   "eval", "densify", "experiment", "mask_repair", "appearance"])
def test_every_option_composes_and_selects_its_file(group):
    """Each option of a group composes, and what lands in the config is that yaml's content."""
    import yaml

    for option in _options(group):
        overrides = [f"{group}={option}"]
        if group == "data" and option != "synthetic":
            overrides.append("data.root=/nonexistent")
        cfg = _compose(overrides)
        raw = yaml.safe_load((CONF / group / f"{option}.yaml").read_text()) or {}
        node = {"densify": cfg.base.densify}.get(group, cfg.get(group))
        if group == "experiment":  # a global bundle: every key it sets lands where it says
            node = cfg
            raw = {k: v for k, v in _flat(raw).items() if not k.startswith(("defaults", "hydra."))}
        for key, value in raw.items():
            if key == "defaults" or isinstance(value, (dict, list)) or str(value).startswith(("${", "???")):
                continue
            got = OmegaConf.select(node, key)
            assert got == value, f"{group}={option}: {key} is {got}, yaml says {value}"


def _flat(raw: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in raw.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_every_experiment_composes_with_its_sweep():
    from omegaconf import OmegaConf

    swept = 0
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):  # one context: composing is the cost
        for option in _options("experiment"):
            cfg = compose(config_name="train", overrides=[f"experiment={option}"], return_hydra_config=True)
            sweep = cfg.hydra.sweeper.params
            if not sweep:  # a recipe or one ablation cell (experiment=fast, fb, ...): no sweep of its own
                continue
            swept += 1
            assert cfg.experiment_name == option and cfg.head.name == "panoptic"
            # every swept value is a composable override that lands: a group picks that option,
            # a value sets that key
            sweep = {k: str(v).split(",") for k, v in sweep.items()}
            groups = [k for k in sweep if k in cfg.hydra.runtime.choices]
            # each option of a swept group, then every plain key at its first value in one compose
            runs = [[(k, v)] for k in groups for v in sweep[k]]
            runs.append([(k, vs[0]) for k, vs in sweep.items() if k not in groups])
            for pairs in filter(None, runs):
                cfg_v = compose(config_name="train", overrides=[f"experiment={option}"] + [f"{k}={v}" for k, v in pairs],
                                return_hydra_config=True)
                for key, v in pairs:
                    choices = cfg_v.hydra.runtime.choices
                    got = choices[key] if key in choices else OmegaConf.select(cfg_v, key)
                    assert str(got) == v, f"experiment={option}: {key}={v} gave {got}"
    assert swept >= 5


def test_ablation_cells_set_the_table_rows():
    assert _compose(["head=panoptic", "experiment=fb"]).head.blend == "feature"
    lbwp = _compose(["head=panoptic", "experiment=lb_wp"])
    assert lbwp.head.blend == "label" and lbwp.loss.weights.warp > 0
    assert _compose(["experiment=lb"]).loss.weights.warp == 0


@pytest.mark.parametrize("launcher", ["parallel", "slurm"])
def test_launcher_configs_compose(launcher):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"hydra/launcher={launcher}"], return_hydra_config=True)
    target = cfg.hydra.launcher._target_
    assert ("Joblib" if launcher == "parallel" else "Slurm") in target


def test_every_base_option_builds_the_class_its_yaml_names():
    from psplat.train.job import build_base

    for option in _options("base"):
        cfg = _compose([f"base={option}"])
        base = build_base(cfg)
        assert type(base).__name__ == cfg.base.params._target_.rsplit(".", 1)[1]
        assert cfg.base.name == option  # yaml stem == the name used in messages


def test_rasterizer_options_build_one_rasterizer_per_primitive_or_fail_clearly():
    from psplat.train.job import build_rasterizer

    for option in _options("rasterizer"):
        cfg = _compose([f"rasterizer={option}"])
        for primitive in ("3dgs", "2dgs"):
            if option == "gsplat" and not torch.cuda.is_available():
                with pytest.raises(RuntimeError, match="CUDA"):
                    build_rasterizer(cfg, primitive)
            else:
                assert primitive in build_rasterizer(cfg, primitive).primitives


def test_rasterizer_options_are_per_primitive():
    """An option of one primitive's rasterizer (eps2d: EWA only) reaches it and not the other."""
    from psplat.train.job import build_rasterizer

    cfg = _compose(["rasterizer.for_3dgs.eps2d=0.1"])
    assert build_rasterizer(cfg, "3dgs").eps2d == 0.1
    assert build_rasterizer(cfg, "2dgs").depth_mode == "surface"  # built without a TypeError
    with pytest.raises(TypeError, match="rasterizer.for_2dgs"):
        build_rasterizer(_compose(["+rasterizer.for_2dgs.eps2d=0.1"]), "2dgs")


def test_rasterizer_yaml_values_are_the_code_defaults():
    """conf/rasterizer/* list every option of each class with the class's own default."""
    import inspect

    import yaml
    from hydra.utils import get_class

    for option in _options("rasterizer"):
        raw = yaml.safe_load((CONF / "rasterizer" / f"{option}.yaml").read_text())
        for key, node in raw.items():
            if not key.startswith("for_"):
                continue
            params = inspect.signature(get_class(node["_target_"])).parameters
            code = {n: p.default for n, p in params.items() if p.default is not inspect.Parameter.empty}
            yaml_opts = {k: v for k, v in node.items() if k != "_target_"}
            assert yaml_opts == code, f"rasterizer={option} {key}: yaml {yaml_opts} != code defaults {code}"


def test_logger_options_build_the_logger_they_name(tmp_path):
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger, WandbLogger

    from psplat.train.job import build_logger

    expected = {"csv": CSVLogger, "wandb": WandbLogger, "tensorboard": TensorBoardLogger}
    for option in _options("logger"):
        logger = build_logger(_compose([f"logger={option}"]), tmp_path)
        if option == "none":
            assert logger is False
        else:
            assert isinstance(logger, expected[option])


def test_base_rasterizer_mismatch_is_a_clear_startup_error():
    from psplat.train.job import build_base, build_rasterizer, check_compatible

    cfg = _compose(["base=2dgs"])
    with pytest.raises(ValueError, match="draws"):
        build_rasterizer(cfg, "nerf")
    with pytest.raises(ValueError, match="base=2dgs draws '2dgs'"):
        check_compatible(build_base(cfg), build_rasterizer(cfg, "3dgs"), cfg.base.name)


def test_densify_stops_with_the_run():
    """refine_stop_iter follows trainer.max_steps (a longer run keeps densifying)."""
    assert _compose(["trainer.max_steps=3000"]).base.densify.refine_stop_iter == 3000
    assert _compose(["trainer=fast"]).base.densify.refine_stop_iter == 500
    assert _compose(["densify=none"]).base.densify.enabled is False


# (target, key) -> why the config's value need not be the callable's default
NOT_A_DEFAULT = {
    ("psplat.bases.surfel.GaussianSurfel", "planar"): "None = merge_planar_voxels' defaults (test_planar_options_...)",
}


def _tied_elsewhere(raw, path: str) -> bool:
    """An interpolation into another config group (${trainer.max_steps} at base.densify,
    ${loss.match.dice} at head.parts...) ties the value to that key by design, so it varies with
    the run and is no default; one inside the node's own group (${...blend}) is compared."""
    if not (isinstance(raw, str) and raw.startswith("${")):
        return False
    inner = raw[2:-1]
    return not inner.startswith(".") and inner.split(".")[0] != path.split(".")[0]


def _signature_defaults(target: str) -> dict:
    """{parameter: default} of a callable; a class whose __init__ takes **kwargs also gets its
    bases' parameters (a subclass passes them on: Gaussian2D -> Gaussian3D)."""
    import inspect

    from hydra.utils import get_object

    obj, found = get_object(target), {}
    chain = [c.__init__ for c in obj.__mro__ if "__init__" in vars(c)] if inspect.isclass(obj) else [obj]
    for fn in chain:
        params = inspect.signature(fn).parameters
        for name, p in params.items():
            if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL) and name not in found:
                found[name] = p.default
        if not any(p.kind == p.VAR_KEYWORD for p in params.values()):
            break
    return {k: v for k, v in found.items() if v is not inspect.Parameter.empty}


def _target_nodes(node, path=""):
    """(path, node) for every dict with a _target_ in a composed config."""
    from omegaconf import DictConfig

    if isinstance(node, DictConfig):
        if "_target_" in node:
            yield path, node
        for key in node:
            yield from _target_nodes(node._get_node(key), f"{path}.{key}" if path else str(key))


def test_config_values_equal_the_code_defaults():
    """For every _target_ node of the default config and of each group's options, each value
    equals the callable's signature default where it has one (interpolations resolved; `auto`
    values and the NOT_A_DEFAULT ties excepted)."""
    from omegaconf import OmegaConf

    groups = ["data", "base", "rasterizer", "head", "densify", "experiment", "loss", "eval", "trainer",
              "logger", "appearance", "mask_repair"]
    seen, mismatches, compared = set(), [], 0
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        configs = [compose(config_name="train")]
        for group in groups:
            for option in _options(group):
                extra = ["data.root=/nonexistent"] if group == "data" and option != "synthetic" else []
                configs.append(compose(config_name="train", overrides=[f"{group}={option}", *extra]))
    for cfg in configs:
        for path, node in _target_nodes(cfg):
            target = node._target_
            defaults = _signature_defaults(target)
            for key in node:
                if key == "_target_" or key not in defaults:
                    continue
                value = OmegaConf.to_container(node, resolve=True)[key]
                raw = OmegaConf.to_container(node, resolve=False)[key]
                if ((target, key, repr(value)) in seen or (target, key) in NOT_A_DEFAULT or value == "auto"
                        or _tied_elsewhere(raw, path)):
                    continue  # auto: sized from the scene at build time (head.num_queries)
                seen.add((target, key, repr(value)))
                compared += 1
                code = defaults[key]
                if isinstance(value, list) and isinstance(code, tuple):
                    code = list(code)
                if value != code:
                    mismatches.append(f"{path}.{key}: config {value!r} != {target} default {code!r}")
    assert compared > 30  # the walk really reached the nodes
    assert not mismatches, "\n".join(sorted(set(mismatches)))


def test_planar_options_are_merge_planar_voxels_defaults():
    """conf/base/surfel.yaml's `planar:` block lists merge_planar_voxels' options at its defaults."""
    import inspect

    from psplat.bases.planar_init import merge_planar_voxels

    params = inspect.signature(merge_planar_voxels).parameters
    code = {k: p.default for k, p in params.items() if p.default is not inspect.Parameter.empty}
    from omegaconf import OmegaConf

    assert OmegaConf.to_container(_compose(["base=surfel"]).base.params.planar) == code
