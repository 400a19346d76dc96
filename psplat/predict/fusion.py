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

Then (`eval.merge_split_queries`, a threshold; null = off) same-class queries that the training
frames' pseudo masks put in one segment far more often than in two are one object split over
two queries, and become one segment (`pseudo_mask_co_ownership`, `merge_split_queries`).
And (`eval.mixed_query_share`; null = off) a query whose rendered thing pixels in the training
frames are split between two classes (the second at least that share) keeps the per-pixel class
(`mixed_queries`): segment-level consistency of the two branches, where the 3D vote would
relabel a whole object with its neighbour's class.
"""

from __future__ import annotations

import torch
from torch import Tensor

from psplat.eval.config import FUSIONS  # noqa: F401  (the option's values live with the option; re-exported)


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


def query_class_fusion(semantic: Tensor, instance_probs: Tensor, query_class: Tensor, thing_ids: Tensor,
                       mixed: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """semantic [H, W] ids, instance_probs [H, W, Q], query_class [Q] -> (class [H, W], instance [H, W]).

    Thing pixels take their argmax query (1-based id) and that query's class; others keep their
    class and get instance 0.  mixed [Q] bool (`mixed_queries`): those queries' pixels keep their
    semantic class instead (one segment per (class, query)), so that a query owning two objects
    of different classes does not relabel one of them.
    """
    q = instance_probs.argmax(-1)
    is_thing = torch.isin(semantic, thing_ids.to(semantic.device))
    cls = query_class[q] if mixed is None else torch.where(mixed.to(q.device)[q], semantic, query_class[q])
    sem = torch.where(is_thing, cls, semantic)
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


# ----------------------------------------------------------------------------- split queries
# Written here: no library merges queries by how they sit in the (unassociated) pseudo masks.
def pseudo_mask_co_ownership(query_maps: list[Tensor], pseudo_semantic: list[Tensor],
                             pseudo_instance: list[Tensor], thing_ids: Tensor, num_queries: int,
                             min_px: int = 20, min_share: float = 0.5) -> tuple[Tensor, Tensor]:
    """How often two queries fall in one pseudo segment of a training frame, and how often in two.

    query_maps: per frame [H, W] argmax query (0-based); pseudo_semantic / pseudo_instance: the
    same frames' pseudo masks [H, W] (ids per frame).  In each frame a query *belongs* to the
    pseudo thing segment that holds at least `min_share` of its pixels inside pseudo thing
    segments (and at least `min_px` of them).  Returns (together [Q, Q], apart [Q, Q]) frame
    counts: both queries belong to the same segment / to different segments (symmetric, zero
    diagonal).
    """
    q_n = num_queries
    together = torch.zeros(q_n, q_n)
    apart = torch.zeros(q_n, q_n)
    things = thing_ids.cpu()
    for q, sem, ins in zip(query_maps, pseudo_semantic, pseudo_instance):
        q, sem, ins = q.cpu().reshape(-1), sem.cpu().reshape(-1), ins.cpu().reshape(-1).long()
        ok = torch.isin(sem, things) & (ins > 0)
        if not ok.any():
            continue
        segs, seg_idx = torch.unique(ins[ok], return_inverse=True)
        counts = torch.zeros(q_n, len(segs))  # pixels of query a in segment k
        counts.index_put_((q[ok], seg_idx), torch.ones(seg_idx.shape[0]), accumulate=True)
        total = counts.sum(1)
        most, where = counts.max(1)
        belongs = (total >= min_px) & (most >= min_share * total)
        same = (where[:, None] == where[None]) & belongs[:, None] & belongs[None]
        both = belongs[:, None] & belongs[None]
        together += same.float()
        apart += (both & ~same).float()
    together.fill_diagonal_(0)
    return together, apart


def query_class_histogram(query_maps: list[Tensor], semantic_maps: list[Tensor], thing_ids: Tensor,
                          num_queries: int, num_classes: int) -> Tensor:
    """[Q, num_classes] pixels of each rendered semantic thing class under each argmax query
    (query_maps: per frame [H, W] 0-based argmax; semantic_maps: the same frames' class ids)."""
    hist = torch.zeros(num_queries, num_classes)
    for q, sem in zip(query_maps, semantic_maps):
        on = torch.isin(sem, thing_ids.to(sem.device))
        hist.index_put_((q[on].cpu(), sem[on].long().cpu()), torch.ones(int(on.sum())), accumulate=True)
    return hist


def mixed_queries(hist: Tensor, share: float) -> Tensor:
    """[Q] bool: queries whose second most frequent thing class holds >= share of their thing pixels
    (hist [Q, C] from `query_class_histogram`): a query straddling, e.g., a chair and a cabinet."""
    if hist.shape[1] < 2:
        return torch.zeros(hist.shape[0], dtype=torch.bool)
    top2 = torch.topk(hist, 2, dim=1).values
    return (top2[:, 1] >= share * hist.sum(1)) & (top2[:, 1] > 0)


def merge_split_queries(together: Tensor, apart: Tensor, query_class: Tensor, threshold: float,
                        min_frames: int = 3) -> Tensor:
    """[Q] the query each query's segments are given to (itself when not merged).

    Two queries of the same class are one object split in two when, over the `min_frames` or
    more training frames where both belong to a pseudo segment, they share one in more than
    `threshold` of them (`pseudo_mask_co_ownership`).  Two distinct touching objects are
    separated by most pseudo masks (merging them is a rate of the mask noise, 0.3 by default),
    the pieces of one object almost never are.  Merges are transitive (connected components); each group
    keeps its lowest query index.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    q_n = query_class.shape[0]
    seen = together + apart
    frac = together / seen.clamp_min(1)
    merge = (seen >= min_frames) & (frac > threshold) & (query_class[:, None] == query_class[None])
    # Transitive groups = connected components of the merge graph (scipy); each group's lowest index.
    _, label = connected_components(csr_matrix(merge.numpy()), directed=False)
    label = torch.as_tensor(label, dtype=torch.long)
    lowest = torch.full((int(label.max()) + 1,), q_n, dtype=torch.long)
    lowest.scatter_reduce_(0, label, torch.arange(q_n), reduce="amin")
    return lowest[label]


def per_frame_unique_ids(instance: Tensor) -> Tensor:
    """[F, H, W] per-frame instance ids -> ids unique across frames (0 stays 0).

    Pseudo-mask ids mean nothing across frames; scored at scene level without this, id 3 of
    frame A and id 3 of frame B would wrongly count as one segment.
    """
    stride = int(instance.max()) + 1
    offsets = torch.arange(instance.shape[0], device=instance.device).view(-1, 1, 1) * stride
    return torch.where(instance > 0, instance + offsets, instance)
