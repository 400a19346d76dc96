"""A run's config and scene checked before anything is built: values out of range or of the wrong
type (`validate_config`: learning rates, loss weights, head.temperature, head.num_queries,
trainer.max_steps / num_threads / *_every), and what the scene must hold for the configured heads
(`check_scene`); each error names its key. `likely_keys` names the settings most likely behind a
divergence (psplat.train.divergence)."""

from __future__ import annotations

import logging
import math
import re
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from psplat.data.checks import SceneFormatError, check_classes_for_instances

log = logging.getLogger("psplat")

LR_KEY = re.compile(r"(^lr$|^lr_|_lr$)")


class ConfigError(ValueError):
    """A config value is out of range or of the wrong type; the message names the key."""


def flat_keys(node: Any, prefix: str = "") -> dict[str, Any]:
    """Resolved config -> {"a.b.c": leaf}; list leaves stay whole."""
    if isinstance(node, dict):
        out = {}
        for k, v in node.items():
            out.update(flat_keys(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: node}


def resolved_dict(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key}={value!r}: expected a number")
    if not math.isfinite(value):
        raise ConfigError(f"{key}={value!r}: expected a finite number")
    return float(value)


def _integer(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{key}={value!r}: expected an integer")
    return value


def validate_config(cfg: DictConfig) -> None:
    """Reject values that would crash late, train forever or train nonsense; names the key."""
    try:
        flat = flat_keys(resolved_dict(cfg))
    except Exception as e:  # an interpolation that does not resolve
        raise ConfigError(f"the config does not resolve: {e}") from e
    for key, value in flat.items():
        leaf = key.rsplit(".", 1)[-1]
        if LR_KEY.search(leaf) and value is not None:
            if _number(key, value) <= 0:
                raise ConfigError(f"{key}={value}: learning rates must be > 0")
        if key.startswith("loss.weights.") and value is not None:
            if _number(key, value) < 0:
                raise ConfigError(f"{key}={value}: loss weights must be >= 0 (0 turns a term off)")
    head = flat.get("head.name")
    if head not in (None, "none"):
        if "head.temperature" in flat and _number("head.temperature", flat["head.temperature"]) <= 0:
            raise ConfigError(f"head.temperature={flat['head.temperature']}: must be > 0 (softmax of A/τ)")
        nq = flat.get("head.num_queries")
        if nq is not None and nq != "auto" and _integer("head.num_queries", nq) < 1:
            raise ConfigError(f"head.num_queries={nq}: must be an integer >= 1 or 'auto'")
    steps = _integer("trainer.max_steps", flat.get("trainer.max_steps"))
    if steps < 1:
        raise ConfigError(f"trainer.max_steps={steps}: must be >= 1 (-1, Lightning's 'no limit', "
                          "would train forever: psplat has no other stop rule)")
    if _integer("trainer.num_threads", flat.get("trainer.num_threads", 0)) < 0:
        raise ConfigError(f"trainer.num_threads={flat['trainer.num_threads']}: must be >= 0 (0 = torch's default)")
    for key in ("trainer.val_every", "trainer.log_every", "trainer.checkpoint_every"):
        if key in flat and _integer(key, flat[key]) < 1:
            raise ConfigError(f"{key}={flat[key]}: must be an integer >= 1")
    size = flat.get("data.image_size")
    if size is not None:
        if not (isinstance(size, (list, tuple)) and len(size) == 2):
            raise ConfigError(f"data.image_size={size!r}: expected [width, height] or null")
        for v in size:
            if _integer("data.image_size", v) < 1:
                raise ConfigError(f"data.image_size={size!r}: width and height must be >= 1")


def likely_keys(cfg: DictConfig, terms: list[str], lrs_first: bool = False) -> list[str]:
    """The config keys a divergence most likely comes from, with their values: every learning
    rate (largest first), and the weights of the non-finite terms (all weights when none is known)."""
    flat = flat_keys(resolved_dict(cfg))
    lrs = [k for k in flat if LR_KEY.search(k.rsplit(".", 1)[-1]) and flat[k] is not None]
    weights = [f"loss.weights.{t}" for t in terms if f"loss.weights.{t}" in flat]
    weights = weights or [k for k in flat if k.startswith("loss.weights.")]
    # The largest values first: a huge lr or weight is the usual culprit.
    lrs.sort(key=lambda k: -abs(float(flat[k])))
    weights.sort(key=lambda k: -abs(float(flat[k])))
    if lrs_first:  # Gaussians leaving the scene: the means' learning rate moves them
        lrs.sort(key=lambda k: "means" not in k)
    keys = lrs[:4] + weights[:3] if lrs_first else weights[:3] + lrs[:4]
    return [f"{k}={flat[k]:g}" for k in keys]




def check_scene(cfg: DictConfig, scene) -> None:
    """What the configured heads need from the scene; raises naming classes.json / the masks."""
    head = cfg.get("head")
    if head is None or head.get("name", "none") == "none":
        return
    if not bool((scene.pseudo_semantic[scene.train_ids] > 0).any()):
        raise SceneFormatError(f"{scene.root / 'pseudo_semantic'}: every training pixel is void (class 0), "
                               "so the semantic head has nothing to learn; check the pseudo masks")
    check_classes_for_instances(scene.classes, scene.root / "classes.json")
    things = torch.as_tensor(scene.classes.thing_ids)
    if not bool(torch.isin(scene.pseudo_semantic[scene.train_ids], things).any()):
        log.warning("%s: no training pixel has a thing class; the instance head will learn nothing",
                    scene.root / "pseudo_semantic")
