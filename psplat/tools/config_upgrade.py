"""Old run folders still load: a config saved before the plugin layout -> today's layout.

Runs written before bases, rasterizers and heads became Hydra `_target_` plugins saved
`base: {name, params}` (no `_target_`), `rasterizer: {name, params}` (one shared option set) and
`head: {name, <options>}` (no `parts`), and kept the fusion rule in `head.fusion`. Runs written
before readers and the densifier were plugins saved `data: {kind, <options>}` (no `reader`) and
`base.densify` without `_target_`. `upgrade` takes the `_target_` nodes from today's conf/ for
the same option names and keeps every value the old run saved, so
`psplat.train.job.build_module(old_cfg, scene)` builds the same model.
"""

from __future__ import annotations

import copy
import inspect

from omegaconf import DictConfig, OmegaConf, open_dict

from psplat.conf import CONF_DIR

CONF = CONF_DIR


def is_legacy(cfg: DictConfig) -> bool:
    head = cfg.get("head")
    return ("_target_" not in cfg.base.params
            or not any(str(k).startswith("for_") for k in cfg.rasterizer)
            or (head is not None and "parts" not in head)
            or _legacy_densify(cfg.base.get("densify"))
            or is_legacy_data(cfg.get("data")))


def is_legacy_data(data) -> bool:
    """A data node saved before readers were `_target_` plugins: `kind`, no `reader`."""
    return data is not None and "reader" not in data and "kind" in data


def _legacy_densify(densify) -> bool:
    return densify is not None and densify.get("enabled", True) and "_target_" not in densify


def upgrade_data(data: DictConfig) -> DictConfig:
    """data {kind: <layout>, ...} -> {name: <layout>, reader: today's reader node, ...} (a copy)."""
    if not is_legacy_data(data):
        return data
    data = copy.deepcopy(data)
    with open_dict(data):
        layout = data.pop("kind")
        data.name = layout
        data.reader = _current("data", layout).reader
    return data


def _current(group: str, option: str, at: str | None = None) -> DictConfig:
    """conf/<group>/<option>.yaml as composed today (its own node only, at its package `at`)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return OmegaConf.select(compose(config_name="train", overrides=[f"{group}={option}"]), at or group)


def _missing_keys(saved, today, prefix: str = "") -> list[str]:
    """Dotted keys of `today` (a plain dict) absent from `saved`."""
    out = []
    for key, value in today.items():
        if key not in saved:
            out.append(f"{prefix}{key}")
        elif isinstance(value, dict) and isinstance(saved.get(key), DictConfig):
            out += _missing_keys(saved[key], value, f"{prefix}{key}.")
    return out


def _with_new_loss_keys(cfg: DictConfig) -> DictConfig:
    """Keys added to conf/loss/default.yaml since the run was saved take today's value there
    (the heads interpolate some, e.g. ${loss.match.max_dice_cost}); the saved values win."""
    if cfg.get("loss") is None:
        return cfg
    today = OmegaConf.to_container(OmegaConf.load(CONF / "loss" / "default.yaml"))
    if not _missing_keys(cfg.loss, today):
        return cfg
    cfg = copy.deepcopy(cfg)
    with open_dict(cfg):
        cfg.loss = OmegaConf.merge(today, cfg.loss)
    return cfg


def upgrade(cfg: DictConfig) -> DictConfig:
    """A copy of `cfg` in today's layout (cfg itself when it already is)."""
    cfg = _with_new_loss_keys(cfg)
    if not is_legacy(cfg):
        return cfg
    from hydra.utils import get_class

    cfg = copy.deepcopy(cfg)
    with open_dict(cfg):
        if is_legacy_data(cfg.get("data")):
            cfg.data = upgrade_data(cfg.data)
        if _legacy_densify(cfg.base.get("densify")):
            target = _current("densify", "default", at="base.densify")._target_
            cfg.base.densify = OmegaConf.merge({"_target_": target}, cfg.base.densify)
        if "_target_" not in cfg.base.params:
            target = _current("base", cfg.base.name).params._target_
            cfg.base.params = OmegaConf.merge({"_target_": target}, cfg.base.params)
        if not any(str(k).startswith("for_") for k in cfg.rasterizer):
            shared = cfg.rasterizer.pop("params", None)
            shared = OmegaConf.to_container(shared) if shared is not None else {}
            for key, node in _current("rasterizer", cfg.rasterizer.name).items():
                if str(key).startswith("for_"):
                    # the old shared options, given to each primitive's class that takes them
                    takes = inspect.signature(get_class(node._target_)).parameters
                    cfg.rasterizer[key] = OmegaConf.merge(node, {k: v for k, v in shared.items() if k in takes})
        head = cfg.get("head")
        if head is not None and "parts" not in head:
            fusion = head.pop("fusion", None)
            # today's parts interpolate the head's own options (${...blend}), which the old run saved
            today = OmegaConf.to_container(_current("head", head.get("name", "none")), resolve=False)
            head.parts = today.get("parts", {})
            for key, value in today.items():  # options added since (e.g. class_prior_power) the parts
                if key != "parts" and key not in head:  # interpolate: today's values; saved ones stay
                    head[key] = value
            if "eval" not in cfg:
                cfg.eval = OmegaConf.to_container(_current("eval", "default"))
                if fusion is not None:
                    cfg.eval.fusion = fusion
    return cfg
