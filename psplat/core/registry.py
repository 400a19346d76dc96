"""The one plugin mechanism: Hydra `_target_` instantiation (the lightning-hydra-template way).

Every part a run is built from is one module plus one yaml whose node names its class, factory
or function in `_target_`; nothing in psplat lists the plugins, so adding one edits no other file.

    conf/base/<name>.yaml        params: {_target_: pkg.mod.MyBase, ...}        -> instantiate(cfg.base.params)
    conf/rasterizer/<name>.yaml  for_<primitive>: {_target_: pkg.mod.MyRast}    -> one per primitive it draws
    conf/head/<name>.yaml        parts: {<key>: {_target_: pkg.mod.factory}}    -> called with scene=, seed=
    conf/densify/<name>.yaml     {_target_: psplat.bases.densify.Densifier, ...} -> at base.densify
    conf/data/<layout>.yaml      reader: {_target_: pkg.mod.read}               -> read(data_cfg) -> SceneData
    conf/logger/<name>.yaml      {_target_: psplat.train.loggers.csv_logger, ...}     -> called with run_dir=, cfg=
    conf/masks/segmenter/*.yaml  {_target_: pkg.mod.MySegmenter, ...}           -> cls(node, vocab, device)

The option's name (`base=2dgs`) is the yaml's file stem: Hydra lists a group's options when an
unknown one is asked for, and `name:` in the yaml repeats the stem for messages.
"""

from __future__ import annotations

from typing import Any, Callable


def resolve(node, where: str) -> Callable[..., Any]:
    """The callable a config node describes, its other keys bound as keyword arguments.

    `where` (e.g. "data.reader") names the node in errors; a `_target_` that does not import
    is an ImportError naming both the key and the dotted path.
    """
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate as hydra_instantiate

    if node is None or "_target_" not in node:
        raise ValueError(f"config node '{where}' has no _target_ (the class or factory to build)")
    try:
        return hydra_instantiate(node, _convert_="all", _partial_=True)
    except InstantiationException as e:  # e.g. a _target_ that does not import
        raise ImportError(f"{where}: cannot resolve _target_ {node['_target_']}: {e.__cause__ or e}") from e


def target(node, where: str) -> Any:
    """The class or function a node's `_target_` names, for plugins called with the node itself
    (a segmenter gets its whole `segmenter` node); errors name the key and the dotted path."""
    from hydra.utils import get_object

    if node is None or "_target_" not in node:
        raise ValueError(f"config node '{where}' has no _target_ (the class or factory to build)")
    try:
        return get_object(node["_target_"])
    except Exception as e:  # ImportError, AttributeError: the path does not resolve
        raise ImportError(f"{where}: cannot resolve _target_ {node['_target_']}: {e}") from e


def instantiate(node, where: str, **kwargs: Any) -> Any:
    """Build the object a config node describes; `where` (e.g. "base.params") names it in errors.

    The node's other keys are the constructor's arguments, as plain dicts and lists; `kwargs`
    (run-time objects such as the scene) are passed as they are, never through OmegaConf.
    """
    factory = resolve(node, where)
    try:
        return factory(**kwargs)
    except (ValueError, TypeError, RuntimeError) as e:
        # The constructor's own error, with the config key that caused it.
        raise type(e)(f"{where} (_target_ {node['_target_']}): {e}") from e
