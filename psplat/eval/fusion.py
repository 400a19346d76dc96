"""Panoptic fusion: a semantic map and an instance map -> one (class, instance id) per pixel.

Two rules (`eval.fusion`):
- `pixel` (the paper's words): per pixel, class = argmax of the semantic map; for thing classes
  the instance id is the argmax query + 1 (a global id, so consistent across views by
  construction); stuff and void get instance 0.
- `query_class` (default): as `pixel`, but each query first gets one thing class, voted in 3D
  over the Gaussians it owns (Σ_g o_g · l_ins(g)[q] · l_sem(g)[c]), and a thing pixel takes the
  class of its argmax thing query.  Without it a query straddling a chair and a table yields a
  (chair, q) *and* a (table, q) segment, and the small one is a false positive that costs RQ;
  with it every query is one segment, as in Mask2Former's inference.
"""

from __future__ import annotations

import torch
from torch import Tensor

FUSIONS = ("query_class", "pixel")


@torch.no_grad()
def query_classes(sem_head, ins_head, params, geom, thing_ids: Tensor) -> Tensor:
    """[Q] class id of each query: the thing class its Gaussians vote for (opacity-weighted).

    sem_head: a SemanticHead (decoder over params["sem_feat"]); ins_head: an InstanceHead.
    """
    l_sem = torch.softmax(sem_head.decoder(params["sem_feat"]), dim=-1)  # [N, C-1] (class ids 1..)
    l_ins = ins_head.gaussian_instance_labels(geom.means, params["ins_feat"])  # [N, Q]
    votes = (l_ins * geom.opacities[:, None]).T @ l_sem  # [Q, C-1]
    is_thing = torch.zeros(votes.shape[1], dtype=torch.bool, device=votes.device)
    is_thing[thing_ids.to(votes.device) - 1] = True
    votes[:, ~is_thing] = -1.0
    return votes.argmax(-1) + 1


def query_class_fusion(semantic: Tensor, instance_probs: Tensor, query_class: Tensor, thing_ids: Tensor
                       ) -> tuple[Tensor, Tensor]:
    """semantic [H, W] ids, instance_probs [H, W, Q], query_class [Q] -> (class [H, W], instance [H, W]).

    Thing pixels take their argmax query (1-based id) and that query's class; others keep their
    class and get instance 0.
    """
    q = instance_probs.argmax(-1)
    is_thing = torch.isin(semantic, thing_ids.to(semantic.device))
    sem = torch.where(is_thing, query_class[q], semantic)
    return sem, torch.where(is_thing, q + 1, torch.zeros_like(q))


def panoptic_fusion(semantic: Tensor, instance: Tensor, thing_ids: Tensor) -> tuple[Tensor, Tensor]:
    """semantic [..] class ids, instance [..] query ids (1-based) -> (class, instance with 0 off things)."""
    is_thing = torch.isin(semantic, thing_ids.to(semantic.device))
    return semantic, torch.where(is_thing, instance, torch.zeros_like(instance))


def drop_small_segments(semantic: Tensor, instance: Tensor, thing_ids: Tensor, min_px: int
                        ) -> tuple[Tensor, Tensor]:
    """[F, H, W] fused maps -> the same with every thing segment (class, instance id) of fewer
    than min_px pixels over all F frames set to void (0, 0) (`eval.min_segment_frac`).

    The minimum-area rule of Mask2Former-style panoptic inference, at scene level: a query that
    owns a few stray pixels in the rendered views is a false positive in scene PQ, void is not.
    """
    thing = torch.isin(semantic, thing_ids.to(semantic.device)) & (instance > 0)
    if min_px <= 0 or not thing.any():
        return semantic, instance
    key = semantic[thing] * (int(instance.max()) + 1) + instance[thing]
    _, inverse, counts = torch.unique(key, return_inverse=True, return_counts=True)
    small = torch.zeros_like(thing)
    small[thing] = counts[inverse] < min_px
    zero = torch.zeros_like(semantic)
    return torch.where(small, zero, semantic), torch.where(small, zero, instance)


def per_frame_unique_ids(instance: Tensor) -> Tensor:
    """[F, H, W] per-frame instance ids -> ids unique across frames (0 stays 0).

    Pseudo-mask ids mean nothing across frames; scored at scene level without this, id 3 of
    frame A and id 3 of frame B would wrongly count as one segment.
    """
    stride = int(instance.max()) + 1
    offsets = torch.arange(instance.shape[0], device=instance.device).view(-1, 1, 1) * stride
    return torch.where(instance > 0, instance + offsets, instance)
