"""The one plugin mechanism: Hydra `_target_` instantiation (the lightning-hydra-template way).

A base, rasterizer or head is one module plus one yaml whose node names its class (or factory)
in `_target_`; nothing else in psplat lists the plugins, so adding one edits no other file.

    conf/base/<name>.yaml        params: {_target_: pkg.mod.MyBase, ...}        -> instantiate(cfg.base.params)
    conf/rasterizer/<name>.yaml  for_<primitive>: {_target_: pkg.mod.MyRast}    -> one per primitive it draws
    conf/head/<name>.yaml        parts: {<key>: {_target_: pkg.mod.factory}}    -> called with scene=, seed=

`Registry` (name -> class, filled by decorators) is kept for the bases' `registry_name`, which
error messages and old callers (`BASES.get("3dgs")`) use; the run builds parts from `_target_`.
"""

from __future__ import annotations

from typing import Any, Callable, Generic, TypeVar

T = TypeVar("T")


def instantiate(node, where: str, **kwargs: Any) -> Any:
    """Build the object a config node describes; `where` (e.g. "base.params") names it in errors.

    The node's other keys are the constructor's arguments, as plain dicts and lists; `kwargs`
    (run-time objects such as the scene) are passed as they are, never through OmegaConf.
    """
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate as hydra_instantiate

    if node is None or "_target_" not in node:
        raise ValueError(f"config node '{where}' has no _target_ (the class or factory to build)")
    try:
        factory = hydra_instantiate(node, _convert_="all", _partial_=True)
    except InstantiationException as e:  # e.g. a _target_ that does not import
        raise ImportError(f"{where}: cannot resolve _target_ {node['_target_']}: {e.__cause__ or e}") from e
    try:
        return factory(**kwargs)
    except (ValueError, TypeError, RuntimeError) as e:
        # The constructor's own error, with the config key that caused it.
        raise type(e)(f"{where} (_target_ {node['_target_']}): {e}") from e


class Registry(Generic[T]):
    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, type[T]] = {}

    def register(self, name: str) -> Callable[[type[T]], type[T]]:
        def deco(cls: type[T]) -> type[T]:
            if name in self._entries:
                raise KeyError(f"{self.kind} '{name}' registered twice")
            self._entries[name] = cls
            cls.registry_name = name  # type: ignore[attr-defined]
            return cls

        return deco

    def get(self, name: str) -> type[T]:
        if name not in self._entries:
            raise KeyError(f"unknown {self.kind} '{name}'; choose one of {sorted(self._entries)}")
        return self._entries[name]

    def names(self) -> list[str]:
        return sorted(self._entries)

    def __contains__(self, name: str) -> bool:
        return name in self._entries
