"""Old run folders still load: a saved config -> today's layout, once, when the folder is loaded.

`psplat.tools.run_folder.load_run` calls `upgrade` on the config a run saved; training never does
(a fresh run is composed from today's conf/). Today's layout is `config_version: 2`
(conf/train.yaml); a config without the key is version 1 (the layout before the packages were
split by job) or, when it has no plugin `_target_`s, version 0:

- 0 -> 1 (`_from_v0`): the plugin layout, below;
- 1 -> 2 (`_from_v1`): `data.mask_*` -> the `mask_repair` group, `_target_`s of moved modules,
  loss keys added since the run.

Version 0 in detail:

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

from hydra import compose, initialize_config_dir
from hydra.utils import get_class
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


CONFIG_VERSION = 2

#: version 1 -> 2: data.<old key> -> mask_repair.<new key>
MASK_REPAIR_KEYS = {
    "mask_depth_tol": "depth_tol", "mask_depth_window": "depth_window", "mask_segment_vote": "segment_vote",
    "mask_segment_vote_own_share": "segment_vote_own_share", "mask_segment_vote_new_share": "segment_vote_new_share",
    "mask_segment_split": "segment_split", "mask_segment_split_threshold": "segment_split_threshold",
    "mask_segment_split_min_apart_views": "segment_split_min_apart_views", "mask_vote_views": "view_vote",
    "mask_vote_depth_tol": "vote_depth_tol",
}
#: version 1 -> 2: modules that moved into packages by job (a saved `_target_` names the old one)
MOVED_MODULES = {
    "psplat.loggers": "psplat.train.loggers", "psplat.guard": "psplat.train.run_dir",
    "psplat.run": "psplat.train.job", "psplat.module": "psplat.model.module",
    "psplat.appearance": "psplat.model.appearance", "psplat.registry": "psplat.core.registry",
    "psplat.eval.fusion": "psplat.predict.fusion", "psplat.eval.split": "psplat.predict.grouping",
    "psplat.eval.pipeline": "psplat.predict.pipeline", "psplat.rasterizers.torch_ewa": "psplat.rasterizers.torch_3dgs",
}


def version_of(cfg: DictConfig) -> int:
    """The layout a saved config was written in (see the module docstring)."""
    if cfg.get("config_version") is not None:
        return int(cfg.config_version)
    return 0 if is_legacy(cfg) else 1


def upgrade(cfg: DictConfig) -> DictConfig:
    """A copy of `cfg` in today's layout (cfg itself when it already is)."""
    version = version_of(cfg)
    if version > CONFIG_VERSION:
        raise ValueError(f"this run was saved with config_version={version}, newer than this psplat "
                         f"({CONFIG_VERSION}); upgrade psplat to load it")
    if version == CONFIG_VERSION:
        return cfg
    if version == 0:
        cfg = _from_v0(cfg)
    return _from_v1(cfg)


def _from_v1(cfg: DictConfig) -> DictConfig:
    """Version 1 -> 2 (a copy)."""
    cfg = copy.deepcopy(_with_new_loss_keys(cfg))
    with open_dict(cfg):
        data = cfg.get("data")
        if data is not None and "mask_repair" not in cfg:
            # a check whose key the run did not save did not run then: start from every check off
            repair = OmegaConf.to_container(_current("mask_repair", "none", at="mask_repair"))
            for old, new in MASK_REPAIR_KEYS.items():
                if old in data:
                    repair[new] = data.pop(old)
            cfg.mask_repair = repair
        _heads_read_their_options(cfg)
        ev = cfg.get("eval")
        if ev is not None and ev.get("gaussian_grouping") is not None and ev.get("merge_split_queries") is not None:
            ev.merge_split_queries = None  # it never applied beside the grouping; today that is an error
        _rename_targets(cfg)
        cfg.config_version = CONFIG_VERSION
    return cfg


def _heads_read_their_options(cfg: DictConfig) -> None:
    """Layout 1 repeated every head option inside `head.parts` (`blend: ${...blend}`); today the
    parts name only their factory, which reads the head's options. Options added since the run
    take today's values (in place)."""
    head = cfg.get("head")
    if head is None or not head.get("parts"):
        return
    if all(set(part.keys()) <= {"_target_"} for part in head.parts.values()):
        return
    today = OmegaConf.to_container(_current("head", head.get("name", "none")), resolve=False)
    head.parts = today.get("parts", {})
    for key, value in today.items():
        if key != "parts" and key not in head:
            head[key] = value


def _rename_targets(node) -> None:
    """Every `_target_` under node that names a moved module -> its new module (in place)."""
    if OmegaConf.is_dict(node):
        for key in list(node.keys()):
            child = node._get_node(key)
            if OmegaConf.is_config(child):
                _rename_targets(child)
            elif key == "_target_" and isinstance(node[key], str):
                for old, new in MOVED_MODULES.items():
                    if node[key].startswith(old + "."):
                        node[key] = new + node[key][len(old):]
                        break
    elif OmegaConf.is_list(node):
        for i in range(len(node)):
            child = node._get_node(i)
            if OmegaConf.is_config(child):
                _rename_targets(child)


def _from_v0(cfg: DictConfig) -> DictConfig:
    """Version 0 -> 1 (a copy): the plugin layout."""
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
