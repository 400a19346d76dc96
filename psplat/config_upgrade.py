"""Old run folders still load: a config saved before the plugin layout -> today's layout.

Runs written before bases, rasterizers and heads became Hydra `_target_` plugins saved
`base: {name, params}` (no `_target_`), `rasterizer: {name, params}` (one shared option set) and
`head: {name, <options>}` (no `parts`), and kept the fusion rule in `head.fusion`. `upgrade`
takes the `_target_` nodes from today's conf/ for the same option names and keeps every value
the old run saved, so `psplat.run.build_module(old_cfg, scene)` builds the same model.
"""

from __future__ import annotations

import copy
import inspect
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

CONF = Path(__file__).resolve().parents[1] / "conf"


def is_legacy(cfg: DictConfig) -> bool:
    head = cfg.get("head")
    return ("_target_" not in cfg.base.params
            or not any(str(k).startswith("for_") for k in cfg.rasterizer)
            or (head is not None and "parts" not in head))


def _current(group: str, option: str) -> DictConfig:
    """conf/<group>/<option>.yaml as composed today (its own node only)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=[f"{group}={option}"])[group]


def upgrade(cfg: DictConfig) -> DictConfig:
    """A copy of `cfg` in today's layout (cfg itself when it already is)."""
    if not is_legacy(cfg):
        return cfg
    from hydra.utils import get_class

    cfg = copy.deepcopy(cfg)
    with open_dict(cfg):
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
            parts = OmegaConf.to_container(_current("head", head.get("name", "none")), resolve=False).get("parts", {})
            head.parts = parts
            if "eval" not in cfg:
                cfg.eval = OmegaConf.to_container(_current("eval", "default"))
                if fusion is not None:
                    cfg.eval.fusion = fusion
    return cfg
