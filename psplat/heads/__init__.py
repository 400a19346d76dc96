"""Heads: per-Gaussian semantic / instance features and what they blend into.

A head is a plugin: one module with a `Head` subclass (and, if it needs the scene, a factory),
plus one `conf/head/<name>.yaml` listing the parts it composes as Hydra `_target_`s. See
docs/extending.md.
"""

from __future__ import annotations

from psplat.core.registry import instantiate
from psplat.heads.base import Head


def build_heads(head_cfg, scene, seed: int = 0) -> dict[str, Head]:
    """conf/head/<name>.yaml -> {key: head}: each `parts.<key>` is instantiated with scene= and seed=.

    `head=none` (no parts) trains appearance only.
    """
    if head_cfg is None:
        return {}
    heads = {}
    for key, node in (head_cfg.get("parts") or {}).items():
        head = instantiate(node, f"head.parts.{key}", scene=scene, seed=int(seed))
        if not isinstance(head, Head):
            raise TypeError(f"head.parts.{key}: {node.get('_target_')} returned {type(head).__name__}, "
                            "expected a psplat.heads.Head")
        if head.key != key:
            raise ValueError(f"head.parts.{key}: the head's key is '{head.key}'; its maps and losses are "
                             f"named by it, so the yaml key must be '{head.key}'")
        heads[key] = head
    return heads


__all__ = ["Head", "build_heads"]
