"""Panoptic heads from config, and panoptic fusion of their maps.

Fusion (the paper's inference): per pixel, class = argmax of the semantic map; for thing
classes the instance id is the argmax query + 1 (a global id, so consistent across views by
construction); stuff and void get instance 0.
"""

from __future__ import annotations

import torch
from torch import Tensor

from psplat.heads.instance import InstanceHead
from psplat.heads.semantic import SemanticHead


def build_panoptic_heads(head_cfg, loss_cfg, scene) -> dict:
    classes = scene.classes
    sem = SemanticHead(num_classes=classes.num_classes, blend=head_cfg.blend,
                       feature_dim=head_cfg.semantic_dim, hidden_dim=head_cfg.semantic_hidden,
                       feature_lr=head_cfg.semantic_feature_lr, lr=head_cfg.semantic_lr)
    match = loss_cfg.get("match", {})
    ins = InstanceHead(num_queries=head_cfg.num_queries, feature_dim=head_cfg.instance_dim,
                       temperature=head_cfg.temperature, attention=head_cfg.attention,
                       feature_lr=head_cfg.instance_feature_lr, lr=head_cfg.query_lr,
                       query_sigma=head_cfg.get("query_sigma"), thing_ids=tuple(classes.thing_ids),
                       match_w_dice=match.get("dice", 1.0), match_w_bce=match.get("bce", 1.0))
    return {"semantic": sem, "instance": ins}


def panoptic_fusion(semantic: Tensor, instance: Tensor, thing_ids: Tensor) -> tuple[Tensor, Tensor]:
    """semantic [..] class ids, instance [..] query ids (1-based) -> (class, instance with 0 off things)."""
    is_thing = torch.isin(semantic, thing_ids.to(semantic.device))
    return semantic, torch.where(is_thing, instance, torch.zeros_like(instance))
