"""The paper's two heads as plugins: `head=panoptic` composes them from conf/head/panoptic.yaml.

Every head is built the same way (see psplat/heads/__init__.py): each entry of `head.parts` is
a Hydra `_target_` called with the scene and the run seed,

    head.parts.<key>: {_target_: <module>.<factory or Head class>, <its options>}
    -> factory(scene=scene, seed=seed, **options) -> Head whose `key` is <key>

The two factories below read what only the scene knows (class count, thing ids, pseudo-mask
centres); they have no defaults, so the yaml is the one place an option's value lives.
"""

from __future__ import annotations

from psplat.heads import build_heads
from psplat.heads.class_prior import DEFAULT_PRIOR_POWER, log_class_prior, pseudo_class_counts
from psplat.heads.instance import InstanceHead
from psplat.heads.label_filter import DEFAULT_EPS, DEFAULT_RADIUS_PX
from psplat.heads.query_init import anchor_frames, mask_anchors, resolve_num_queries
from psplat.heads.semantic import SemanticHead


QUERY_INITS = ("points", "masks")


def semantic_head(*, scene, seed: int, blend: str, feature_dim: int, hidden_dim: int, feature_lr: float,
                  lr: float, edge_radius_px: int | None = None, edge_min_weight: float = 0.2,
                  prior_power: float = DEFAULT_PRIOR_POWER, filter_radius_px: int | None = DEFAULT_RADIUS_PX,
                  filter_eps: float = DEFAULT_EPS) -> SemanticHead:
    """Label (LB) or feature (FB) blending over the scene's classes.  edge_* (`loss.edge_weight`)
    default to off so that run folders saved before the keys existed load as they trained.
    prior_power (`head.class_prior_power`, psplat/heads/class_prior.py) changes only the argmax,
    never training, so a run folder saved before the key existed gets today's default; so do
    filter_* (`head.label_filter_px` / `_eps`, psplat/heads/label_filter.py)."""
    n = scene.classes.num_classes
    log_prior = log_class_prior(pseudo_class_counts(scene, n)) if prior_power > 0 else None
    return SemanticHead(num_classes=n, blend=blend, feature_dim=feature_dim,
                        hidden_dim=hidden_dim, feature_lr=feature_lr, lr=lr, seed=seed,
                        edge_radius_px=edge_radius_px, edge_min_weight=edge_min_weight,
                        prior_power=prior_power, log_prior=log_prior,
                        filter_radius_px=filter_radius_px, filter_eps=filter_eps)


def instance_head(*, scene, seed: int, num_queries: int | str, feature_dim: int, temperature: float,
                  attention: str, feature_lr: float, lr: float, query_sigma: float | None,
                  query_max_sigma_ratio: float | None, query_init: str, match_dice: float,
                  match_bce: float, match_max_dice_cost: float | None = None,
                  match_co_owner_share: float | None = None, edge_radius_px: int | None = None,
                  edge_min_weight: float = 0.2, filter_radius_px: int | None = DEFAULT_RADIUS_PX,
                  filter_eps: float = DEFAULT_EPS) -> InstanceHead:
    """Query-guided instances over the scene's thing classes; queries start per `query_init`.

    match_max_dice_cost and match_co_owner_share default to None (off) so that run folders saved
    before the keys existed load; filter_* (predictions only) to today's defaults.
    """
    if query_init not in QUERY_INITS:
        raise ValueError(f"head.query_init must be points or masks, got '{query_init}'")
    classes = scene.classes

    anchors = mask_anchors(scene, anchor_frames(scene.train_ids), classes.thing_ids)  # centres, classes, frames
    num_queries = resolve_num_queries(num_queries, scene, anchors)  # 'auto': sized to the scene
    ins = InstanceHead(num_queries=num_queries, feature_dim=feature_dim, temperature=temperature,
                       attention=attention, feature_lr=feature_lr, lr=lr, query_sigma=query_sigma,
                       query_max_sigma_ratio=query_max_sigma_ratio, seed=seed,
                       thing_ids=tuple(classes.thing_ids), match_w_dice=match_dice, match_w_bce=match_bce,
                       match_max_dice_cost=match_max_dice_cost, match_co_owner_share=match_co_owner_share,
                       edge_radius_px=edge_radius_px, edge_min_weight=edge_min_weight,
                       filter_radius_px=filter_radius_px, filter_eps=filter_eps)
    if query_init == "masks":
        ins.use_query_anchors(anchors[0])
    return ins


def build_panoptic_heads(head_cfg, loss_cfg=None, scene=None, seed: int = 0) -> dict:
    """Old entry point: conf/head/panoptic.yaml -> {"semantic": ..., "instance": ...}.

    `loss_cfg` is unused (the matcher's weights reach the head through the yaml's interpolation).
    """
    return build_heads(head_cfg, scene, seed)
