"""The paper's two heads as plugins: `head=panoptic` composes them from conf/head/panoptic.yaml.

Every head is built the same way (see psplat/heads/__init__.py): each entry of `head.parts` is
a Hydra `_target_` called with the scene and the run seed (and, when the factory takes them, the
head's own options and the loss node),

    head.parts.<key>: {_target_: <module>.<factory or Head class>}
    -> factory(scene=scene, seed=seed, options=<head node>, loss=<loss node>) -> Head with key <key>

conf/head/panoptic.yaml lists each option once, flat (`head.blend=feature` on the command line);
the two factories below turn them, with what only the scene knows (class count, thing ids,
pseudo-mask centres), into the heads. `PanopticOptions` has no defaults: the yaml is the one
place an option's value lives.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from psplat.core.options import check_keys
from psplat.heads import build_heads
from psplat.heads.class_prior import log_class_prior, pseudo_class_counts
from psplat.heads.instance import InstanceHead
from psplat.heads.query_init import anchor_frames, mask_anchors, resolve_num_queries
from psplat.heads.semantic import SemanticHead

QUERY_INITS = ("points", "masks")


@dataclass(frozen=True)
class PanopticOptions:
    """conf/head/panoptic.yaml, every option documented there."""

    blend: str
    attention: str
    num_queries: int | str
    semantic_dim: int
    semantic_hidden: int
    instance_dim: int
    temperature: float
    query_init: str
    query_sigma: float | None
    query_max_sigma_ratio: float | None
    class_prior_power: float
    label_filter_px: int | None
    label_filter_eps: float
    semantic_feature_lr: float
    semantic_lr: float
    instance_feature_lr: float
    query_lr: float

    @classmethod
    def from_mapping(cls, head: Mapping[str, Any]) -> "PanopticOptions":
        """The head node (its `name` and `parts` aside) -> options; unknown or missing keys named."""
        opts = {k: v for k, v in dict(head).items() if k not in ("name", "parts")}
        check_keys(cls, opts, "head=panoptic", "conf/head/panoptic.yaml")
        return cls(**opts)


def _edge(loss: Mapping) -> dict:
    """loss.edge_weight -> the heads' pixel-weight arguments."""
    return {"edge_radius_px": loss["edge_weight"]["radius_px"], "edge_min_weight": loss["edge_weight"]["min_weight"]}


def semantic_head(*, scene, seed: int, options: Mapping, loss: Mapping) -> SemanticHead:
    """Label (LB) or feature (FB) blending over the scene's classes. `head.class_prior_power`
    (psplat/heads/class_prior.py) changes only the argmax, never training; so do
    `head.label_filter_px` / `_eps` (psplat/heads/label_filter.py)."""
    o = options if isinstance(options, PanopticOptions) else PanopticOptions.from_mapping(options)
    n = scene.classes.num_classes
    log_prior = log_class_prior(pseudo_class_counts(scene, n)) if o.class_prior_power > 0 else None
    return SemanticHead(num_classes=n, blend=o.blend, feature_dim=o.semantic_dim,
                        hidden_dim=o.semantic_hidden, feature_lr=o.semantic_feature_lr, lr=o.semantic_lr,
                        seed=seed, prior_power=o.class_prior_power, log_prior=log_prior,
                        filter_radius_px=o.label_filter_px, filter_eps=o.label_filter_eps, **_edge(loss))


def instance_head(*, scene, seed: int, options: Mapping, loss: Mapping) -> InstanceHead:
    """Query-guided instances over the scene's thing classes; queries start per `head.query_init`;
    the Hungarian matching cost's weights come from `loss.match`."""
    o = options if isinstance(options, PanopticOptions) else PanopticOptions.from_mapping(options)
    if o.query_init not in QUERY_INITS:
        raise ValueError(f"head.query_init must be points or masks, got '{o.query_init}'")
    match = loss["match"]
    classes = scene.classes
    anchors = mask_anchors(scene, anchor_frames(scene.train_ids), classes.thing_ids)  # centres, classes, frames
    num_queries = resolve_num_queries(o.num_queries, scene, anchors)  # 'auto': sized to the scene
    ins = InstanceHead(num_queries=num_queries, feature_dim=o.instance_dim, temperature=o.temperature,
                       attention=o.attention, feature_lr=o.instance_feature_lr, lr=o.query_lr,
                       query_sigma=o.query_sigma, query_max_sigma_ratio=o.query_max_sigma_ratio, seed=seed,
                       thing_ids=tuple(classes.thing_ids), match_w_dice=match["dice"], match_w_bce=match["bce"],
                       match_max_dice_cost=match["max_dice_cost"], match_co_owner_share=match["co_owner_share"],
                       filter_radius_px=o.label_filter_px, filter_eps=o.label_filter_eps, **_edge(loss))
    if o.query_init == "masks":
        ins.use_query_anchors(anchors[0])
    return ins


def build_panoptic_heads(head_cfg, loss_cfg=None, scene=None, seed: int = 0) -> dict:
    """conf/head/panoptic.yaml (+ conf/loss) -> {"semantic": ..., "instance": ...}."""
    return build_heads(head_cfg, scene, seed, loss_cfg)
