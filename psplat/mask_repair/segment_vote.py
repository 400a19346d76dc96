"""Whole pseudo segments whose class the other views contradict are relabelled
(`mask_repair.segment_vote`).

A 2D segmenter's commonest gross error is a whole segment of the wrong class in one frame: the
floor called "ceiling", a table called "cabinet".  Where such a frame is one of the few that
see a region (the start or the end of a camera path), the 3D model learns the wrong class there
and every view of the region shows it (generated room 2 at twice the default noise: a floor patch
seen by two adjacent, flipped frames is rendered as ceiling in five test views, ceiling PQ
95 -> 61).

The per-pixel vote (`mask_repair.view_vote`) fixes these too, but it also relabels every boundary
pixel and every thin structure the jittered neighbours miss (13-26 % of the pixels).  This one
acts on whole segments only, and only on clear contradictions, so it leaves boundaries, thin
structures and merged objects alone:

* a segment is a thing segment (class, instance id) or all of one stuff class in a frame (what
  a panoptic segmenter emits);
* its pixels with depth are projected into the `views` most similar training views; a view
  votes at a pixel with its own label where its sensor depth agrees within `depth_tol` (the
  vote of `psplat.mask_repair.view_vote`, the segment's own frame excluded);
* the segment is relabelled to class d when, among the votes of the segment's kind (thing or
  stuff), at most `max_own_share` are for its own class and at least `min_new_share` for d, and
  at least half of all its votes are of its kind.  Only classes of the segment's kind are
  candidates, so a thin lamp pole that the neighbours' masks call "wall" is never touched, and a
  thing segment keeps its instance id;
* segments with fewer than `min_votes` votes of their kind keep their class.

Written here: no library votes segment labels across RGB-D views.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from psplat.data.scene_reader import replace_training_masks
from psplat.mask_repair.view_vote import TrainingStack, view_votes

# The options a run sets (views, depth_tol, the two shares) have their values in
# conf/mask_repair/default.yaml only; this one is the algorithm's own.
#: a segment is judged only with at least this many votes
DEFAULT_MIN_VOTES = 50


def segment_index(semantic: Tensor, instance: Tensor, thing: Tensor) -> tuple[Tensor, Tensor]:
    """One frame's pseudo segments.

    semantic, instance [H, W] int64 (0 = void / no instance); thing [C] bool per class id.
    -> (seg [H, W] int64 with -1 on void, seg_class [S] int64). A thing pixel's segment is its
    (class, instance id); a stuff pixel's (or an id-less thing pixel's) is its class.
    """
    ids = torch.where(thing[semantic] & (instance > 0), instance, torch.zeros_like(instance))
    key = semantic * (int(ids.max()) + 1) + ids
    key = torch.where(semantic > 0, key, torch.full_like(key, -1))
    uniq, seg = torch.unique(key, return_inverse=True)
    start = int((uniq < 0).sum())  # void sorts first
    seg = seg - start
    seg[key < 0] = -1
    return seg, uniq[start:] // (int(ids.max()) + 1)


def relabel_segments(seg: Tensor, seg_class: Tensor, votes: Tensor, thing: Tensor,
                     max_own_share: float, min_new_share: float, min_votes: int) -> Tensor:
    """-> [S] int64 new class per segment (its own where the votes do not contradict it).

    seg [H*W] int64 (-1 = void), seg_class [S], votes [H*W, C] int32 (the other views' labels
    at each pixel), thing [C] bool.
    """
    num_seg, num_classes = seg_class.numel(), votes.shape[1]
    per_seg = torch.zeros(num_seg, num_classes, dtype=torch.float64)
    on = seg >= 0
    per_seg.index_add_(0, seg[on], votes[on].double())
    per_seg[:, 0] = 0  # void never votes (vote counts skip it; kept explicit)
    same_kind = thing[None, :] == thing[seg_class][:, None]  # [S, C]
    same_kind[:, 0] = False
    kind_votes = torch.where(same_kind, per_seg, torch.zeros_like(per_seg))
    n_kind, n_all = kind_votes.sum(1), per_seg.sum(1)
    share = kind_votes / n_kind.clamp_min(1)[:, None]
    own = share.gather(1, seg_class[:, None]).squeeze(1)
    best_share, best = share.max(1)
    flip = ((n_kind >= min_votes) & (n_kind >= 0.5 * n_all) & (own <= max_own_share)
            & (best_share >= min_new_share) & (best != seg_class))
    return torch.where(flip, best, seg_class)


def _keep_instances_apart(sem: Tensor, ins: Tensor, seg: Tensor, changed: Tensor, thing: Tensor,
                          id_max: int) -> None:
    """A relabelled thing segment whose (new class, id) another segment of the frame already has
    gets a fresh id (in place): layouts that number instances per class would otherwise fuse
    the two (no fresh id above id_max, the id storage's largest: that segment keeps its id).
    sem, ins, seg [H, W]; changed [S] bool."""
    for s in changed.nonzero().flatten().tolist():
        mine = seg == s
        c = int(sem[mine][0])
        if not bool(thing[c]):
            continue
        i = int(ins[mine][0])
        if i > 0 and bool(((sem == c) & (ins == i) & ~mine).any()) and int(ins.max()) < id_max:
            ins[mine] = int(ins.max()) + 1


def repair_flipped_segments(scene, views: int, depth_tol: float, *, max_own_share: float,
                            min_new_share: float, min_votes: int = DEFAULT_MIN_VOTES, progress: bool = False
                            ) -> dict[str, float]:
    """Relabel the training frames' contradicted pseudo segments of `scene` in place.

    -> {"segments": number of segments relabelled, "pixels": share of the training pixels
    relabelled}. Test frames are left alone (their masks never reach training). Instance ids
    stay, except where a relabelled segment's (class, id) is taken (_keep_instances_apart).
    """
    if views < 1:
        raise ValueError(f"mask_repair.segment_vote must be >= 1 (views) or null, got {views}")
    if not 0.0 < depth_tol < 1.0:
        raise ValueError(f"mask_repair.vote_depth_tol must be in (0, 1), got {depth_tol}")
    if not 0.0 <= max_own_share < min_new_share <= 1.0:
        raise ValueError("mask_repair.segment_vote_own_share must be >= 0 and below "
                         f"mask_repair.segment_vote_new_share <= 1, got {max_own_share} and {min_new_share}")
    st = TrainingStack.of(scene, views)
    if st is None:
        return {"segments": 0, "pixels": 0.0}
    ids, labels, thing = st.ids, st.labels, st.thing
    sem_all = scene.pseudo_semantic.raw.copy()
    ins_all = scene.pseudo_instance.raw.copy()
    segments = pixels = 0
    for a in st.steps("checking pseudo segments", progress):
        i = ids[a]
        ins = torch.as_tensor(ins_all[i]).long()
        seg, seg_class = segment_index(labels[a], ins, thing)
        if seg_class.numel() == 0:
            continue
        votes = view_votes(labels, st.depths, st.K, st.c2w, a, st.neighbours[a], st.num_classes, depth_tol)
        new = relabel_segments(seg.reshape(-1), seg_class, votes, thing, max_own_share,
                               min_new_share, min_votes)
        changed = new != seg_class
        if not bool(changed.any()):
            continue
        segments += int(changed.sum())
        hit = (seg >= 0) & changed[seg.clamp_min(0)]
        pixels += int(hit.sum())
        sem = labels[a].clone()
        sem[hit] = new[seg[hit]]
        sem_all[i] = sem.numpy().astype(sem_all.dtype)
        _keep_instances_apart(sem, ins, seg, changed, thing, int(np.iinfo(ins_all.dtype).max))
        ins_all[i] = ins.numpy().astype(ins_all.dtype)
    replace_training_masks(scene, sem_all, ins_all)
    return {"segments": segments, "pixels": pixels / (len(ids) * scene.height * scene.width)}
