"""Heads: per-Gaussian semantic / instance features and what they blend into.

A head is a plugin: one module with a `Head` subclass (and, if it needs the scene, a factory),
plus one `conf/head/<name>.yaml` listing the parts it composes as Hydra `_target_`s. See
docs/extending.md.
"""

from __future__ import annotations

import inspect

from hydra.utils import get_object

from psplat.core.registry import instantiate
from psplat.heads.base import Head


def build_heads(head_cfg, scene, seed: int = 0, loss_cfg=None) -> dict[str, Head]:
    """conf/head/<name>.yaml -> {key: head}: each `parts.<key>` is instantiated with scene= and
    seed=, and with options= (the head node's own options, each listed once there) and loss= (the
    loss node) when its factory takes them.

    `head=none` (no parts) trains appearance only.
    """
    if head_cfg is None:
        return {}
    options = {k: v for k, v in head_cfg.items() if k not in ("name", "parts")}
    heads = {}
    for key, node in (head_cfg.get("parts") or {}).items():
        takes = _parameters(node.get("_target_"))
        extra = {name: value for name, value in (("options", options), ("loss", loss_cfg)) if name in takes}
        head = instantiate(node, f"head.parts.{key}", scene=scene, seed=int(seed), **extra)
        if not isinstance(head, Head):
            raise TypeError(f"head.parts.{key}: {node.get('_target_')} returned {type(head).__name__}, "
                            "expected a psplat.heads.Head")
        if head.key != key:
            raise ValueError(f"head.parts.{key}: the head's key is '{head.key}'; its maps and losses are "
                             f"named by it, so the yaml key must be '{head.key}'")
        heads[key] = head
    return heads


def _parameters(target) -> set[str]:
    """Parameter names of a part's factory (a class: its __init__), to pass it only what it takes;
    an unknown target is left for `instantiate` to report with its key."""
    try:
        return set(inspect.signature(get_object(str(target))).parameters)
    except (ImportError, AttributeError, ValueError, TypeError):
        return set()


__all__ = ["Head", "build_heads"]
