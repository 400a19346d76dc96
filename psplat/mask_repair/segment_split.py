"""Merged thing segments that the other views hold apart are split (`mask_repair.segment_split`).

A 2D segmenter often puts two touching objects of one class (two boxes on a shelf, a row of
cabinets) into one segment.  Instance ids are per frame, so one-to-one matching then teaches one
query to cover both; where most frames merge a pair, the trained queries mix the objects and
the evaluation's grouping (psplat.predict.grouping) can only cut them apart along the noisy line the
Gaussians give (generated room 0 at twice the default noise: boxes merged in ~80 % of the frames
that see two of them, the three boxes scored at SQ 0.64-0.78).

The frames that do separate a pair are still there, and with depth and poses they say, pixel for
pixel, which part of a merged segment is which object.  For every thing segment of a training
frame:

1. up to `samples` of its pixels with depth (off the segment's own 2 px rim) are projected into
   the `views` most similar training views; a view reads its own instance id at a sample where
   its sensor depth agrees within `depth_tol`, its class is the segment's, and no other segment
   lies within `edge_px` pixels (a boundary a few pixels off would otherwise look like a split):
   obs [samples, views], -1 elsewhere;
2. the samples are grouped into parts.  By default (`min_apart_views`, 2) a part must be held
   apart from the others by at least that many views: a view holds two parts apart when each
   part's most read id covers 70 % of its reads and the ids differ (`views_holding_apart`).
   Candidates come from average linkage over the number of views that read two samples with
   different ids (`cluster_by_apart_views`); candidates too few views hold apart are joined
   (`join_unconfirmed`), and each sample is placed in the part of the candidate it is least held
   apart from, or nowhere when two parts are about as close (a sample at the line).  Why a count
   and not a share: a segmenter fuses touching objects far more often than it cuts one object in
   two.  Generated room 6 at twice the default noise: its stacked boxes are merged in 18 of the
   ~20 views that see both, and 1-2 views draw the line; one object's two halves are held apart
   by two views in 0-0.3 % of the objects of rooms 0, 2, 3 and 6.  A share rule cannot tell the
   two apart.  With `min_apart_views=None` the older share rule decides instead: the grouping's
   own average linkage (`psplat.multiview.co_membership.cluster_query`, threshold `threshold`), parts
   together in more than `threshold` of the views that see both stay one object;
3. each pixel of the segment takes the part of its nearest placed sample that at least 3 views
   read (image distance); the largest part keeps the id, every other one gets a fresh id of the
   frame.

Classes never change, stuff is never touched, and a segment the views hardly see keeps its id
(a part needs 20 samples; the share rule also 3 views per pair).  Test frames are untouched.
Written here: no library splits 2D segments by their 3D co-membership in other views.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from psplat.core.geometry import camera_to_world, depth_to_camera_points, world_to_pixels
from psplat.data.scene_reader import replace_training_masks
from psplat.mask_repair.segment_vote import segment_index
from psplat.mask_repair.view_vote import NEAR, TrainingStack
from psplat.multiview.co_membership import cluster_query, piece_overlap, segment_edges

# The options a run sets (views, threshold, min_apart_views) have their values in
# conf/mask_repair/default.yaml only; these two are the algorithm's own.
#: pixels sampled per segment
DEFAULT_SAMPLES = 256
#: a sample is read only where no other segment lies within this many pixels
DEFAULT_EDGE_PX = 2
#: a sample counts where at least this many views read it, and a pair where this many read both
MIN_VIEWS = 3
#: a view holds two parts apart when each part's most read id covers this share of its reads ...
APART_STRONG = 0.7
#: ... of at least this many read samples per part (views_holding_apart)
APART_MIN_READ = 5
#: the candidates' linkage cut, x min_apart_views (cluster_by_apart_views); also the margin by
#: which a sample must be nearer one part than any other to be placed.  Chosen on the training
#: masks of rooms 0-4 (0.1 / 0.15 / 0.25 / 0.5; docs/data.md)
APART_CUT = 0.15


def sample_pixels(mask: Tensor, interior: Tensor, count: int, seed: int) -> Tensor:
    """[k] flat pixel indices: up to `count` of mask's pixels, from `interior` where it has enough
    (mask, interior [H, W] bool), drawn without replacement with a fixed seed (runs repeat)."""
    pool = (mask & interior).reshape(-1).nonzero().flatten()
    if pool.numel() < count:
        pool = mask.reshape(-1).nonzero().flatten()
    if pool.numel() <= count:
        return pool
    g = torch.Generator().manual_seed(int(seed))
    return pool[torch.randperm(pool.numel(), generator=g)[:count]].sort().values


def neighbour_ids(points: Tensor, cls: Tensor, semantic: Tensor, instance: Tensor, edges: Tensor,
                  depths: Tensor, K: Tensor, c2w: Tensor, sources: list[int], depth_tol: float) -> Tensor:
    """The instance id each source view gives each point: [n, len(sources)] int64, -1 where unseen.

    points [n, 3] world (float64), cls [n] the class asked for; semantic, instance [F, H, W]
    int64, edges [F, H, W] bool (pixels within the rim of another segment), depths [F, H, W],
    K [F, 3, 3], c2w [F, 4, 4].  A view answers where the point is in view, its sensor depth
    agrees within depth_tol (relative), its class is cls, its id > 0 and the pixel is no rim.
    """
    h, w = semantic.shape[-2:]
    obs = torch.full((points.shape[0], len(sources)), -1, dtype=torch.long)
    for k, j in enumerate(sources):
        u, v, z, in_view = world_to_pixels(points, c2w[j], K[j], w, h, NEAR)
        u, v = u.clamp(0, w - 1), v.clamp(0, h - 1)
        dj = depths[j][v, u].double()
        ids = instance[j][v, u]
        ok = (in_view & (dj > 0) & ((dj - z).abs() < depth_tol * z) & (semantic[j][v, u] == cls)
              & (ids > 0) & ~edges[j][v, u])
        obs[ok, k] = ids[ok]
    return obs


def largest_first(part: Tensor, placed: Tensor) -> Tensor:
    """part [n] >= 0, placed [n] bool -> the parts of the placed samples renumbered 0, 1, ... by
    size (ties: the lower old index first), -1 where not placed; a part with no placed sample
    disappears."""
    kept, sizes = part[placed].unique(return_counts=True)
    rank = torch.full((int(part.max()) + 1,), -1, dtype=torch.long)
    rank[kept[torch.argsort(sizes, descending=True, stable=True)]] = torch.arange(kept.numel())
    return torch.where(placed, rank[part], torch.full_like(part, -1))


def views_holding_apart(obs: Tensor, part: Tensor, n_parts: int, strong: float = APART_STRONG,
                        min_read: int = APART_MIN_READ) -> Tensor:
    """[P, P] int64: for each pair of parts, the views that hold them apart.

    obs [n, V] ids the views read (-1 = unread), part [n] in 0..P-1.  A view holds parts i and j
    apart when it reads at least min_read samples of each, each part's most read id covers at
    least `strong` of its reads, and the two ids differ: that view's segmenter drew a line between
    the two parts.  (A boundary a few pixels off moves a handful of samples, not the majority.)
    """
    n_views = obs.shape[1]
    major = torch.full((n_parts, n_views), -1, dtype=torch.long)  # each part's firm id per view
    for v in range(n_views):
        for p in range(n_parts):
            read = obs[(part == p) & (obs[:, v] >= 0), v]
            if read.numel() < min_read:
                continue
            mode, _ = torch.mode(read)
            if float((read == mode).float().mean()) >= strong:
                major[p, v] = mode
    firm = major >= 0
    return ((major[:, None, :] != major[None, :, :]) & firm[:, None, :] & firm[None, :, :]).sum(-1)


def join_unconfirmed(obs: Tensor, cluster: Tensor, min_views: int) -> Tensor | None:
    """Parts of one segment (cluster [n] in 0..P-1) that fewer than min_views views hold apart
    are joined, the least held-apart pair first; -> [n] part index (0 = largest) or None (one part).

    Why a count of views and not a share: see the module docstring (step 2).
    """
    part = cluster.clone()
    while True:
        n_parts = int(part.max()) + 1
        if n_parts < 2:
            return None
        apart = views_holding_apart(obs, part, n_parts)
        apart.fill_diagonal_(torch.iinfo(torch.long).max)
        a, b = divmod(int(apart.argmin()), n_parts)
        if int(apart[a, b]) >= min_views:
            break
        keep, drop = min(a, b), max(a, b)
        part[part == drop] = keep
        part[part > drop] -= 1
    return largest_first(part, torch.ones_like(part, dtype=torch.bool))


def cluster_by_apart_views(obs: Tensor, min_views: int, min_size: int = 20) -> Tensor | None:
    """obs [n, V] ids the views read (-1 = unread) -> [n] part index (0 = largest; -1 = a sample no
    view places) or None (one part).

    Candidates: average linkage over the number of views that read two samples with different
    ids, cut at APART_CUT x min_views (within one object that count is ~0: a boundary off by a few
    pixels touches few pairs; across two merged objects it is the number of views that separate
    them, less the views that miss one of the two samples).  The cut is low on purpose: a
    candidate too many is joined again below, a candidate missing is a merge left in.
    Clusters under min_size samples join the candidate they are least held apart from; candidates
    that fewer than min_views views hold apart as a whole are joined (join_unconfirmed); each
    sample is then placed in the part of its least-held-apart candidate, if clearly (-1 if not).
    """
    from scipy.cluster.hierarchy import fcluster, linkage

    n = obs.shape[0]
    if n < 2 * min_size:
        return None
    same, both = piece_overlap(obs, torch.arange(n), n)
    apart = both - same  # [n, n] views reading the pair with two ids
    iu = torch.triu_indices(n, n, 1)
    label = torch.as_tensor(fcluster(linkage(apart[iu[0], iu[1]].numpy(), "average"), min_views * APART_CUT,
                                     "distance")) - 1
    sizes = torch.bincount(label)
    big = (sizes >= min_size).nonzero().flatten()
    if big.numel() < 2:
        return None
    to_cand = torch.stack([apart[:, label == b].mean(1) for b in big.tolist()], dim=1)  # [n, B]
    cand = to_cand.argmin(1)  # small clusters' samples join the candidate least held apart
    is_big = torch.isin(label, big)
    cand[is_big] = torch.searchsorted(big, label[is_big])
    cand_part = join_unconfirmed(obs, cand, min_views)
    if cand_part is None:
        return None
    # cand_part [n] -> each candidate's part; join_unconfirmed only ever joins whole candidates
    part_of = torch.zeros(big.numel(), dtype=torch.long)
    part_of[cand] = cand_part
    n_parts = int(part_of.max()) + 1
    # Each sample goes to the part holding the candidate it is least held apart from.  Samples no
    # view places (near the line, where the separating views see a rim and every other view one
    # segment; or read by too few views) are as close to a candidate of another part: they must
    # not draw the line (-1), and the pixels around them follow the nearest placed sample.
    to_part = torch.stack([to_cand[:, part_of == p].amin(1) for p in range(n_parts)], dim=1)  # [n, P]
    two = to_part.topk(2, dim=1, largest=False)
    part = two.indices[:, 0]
    placed = (two.values[:, 1] - two.values[:, 0]) >= min_views * APART_CUT
    out = largest_first(part, placed)
    return out if int(out.max()) >= 1 else None


def split_labels(mask: Tensor, sample_idx: Tensor, cluster: Tensor) -> Tensor:
    """[H, W] int64: each pixel of mask [H, W] bool takes the cluster of its nearest sample
    (sample_idx [k] flat indices, cluster [k]); -1 off the mask.  Nearest in the image plane
    (scipy's k-d tree), so pixels without depth follow their surroundings."""
    from scipy.spatial import cKDTree

    h, w = mask.shape
    out = torch.full((h, w), -1, dtype=torch.long)
    px = mask.nonzero()  # [m, 2] (row, col)
    samples = torch.stack([sample_idx // w, sample_idx % w], dim=1)
    _, nearest = cKDTree(samples.numpy()).query(px.numpy(), k=1)
    out[px[:, 0], px[:, 1]] = cluster[torch.as_tensor(nearest)]
    return out


def split_merged_segments(scene, views: int, depth_tol: float, *, threshold: float,
                          min_apart_views: int | None, samples: int = DEFAULT_SAMPLES,
                          edge_px: int = DEFAULT_EDGE_PX, progress: bool = False) -> dict[str, float]:
    """Split the training frames' thing segments of `scene` that the other views hold apart (in place).

    -> {"segments": number of segments split, "pieces": new segments made, "pixels": share of
    the training pixels given a new id}.  Every view reads the masks as they were before any
    split (the result does not depend on the frame order).  min_apart_views: parts must be held
    apart by this many views (cluster_by_apart_views); None = the share rule at `threshold`
    (cluster_query), which is otherwise unused.
    """
    if views < 1:
        raise ValueError(f"mask_repair.segment_split must be >= 1 (views) or null, got {views}")
    if not 0.0 < depth_tol < 1.0:
        raise ValueError(f"mask_repair.vote_depth_tol must be in (0, 1), got {depth_tol}")
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"mask_repair.segment_split_threshold must be in (0, 1), got {threshold}")
    if samples < 40:
        raise ValueError(f"split_merged_segments: samples must be >= 40 (two clusters of 20), got {samples}")
    if edge_px < 0:
        raise ValueError(f"split_merged_segments: edge_px must be >= 0, got {edge_px}")
    if min_apart_views is not None and (int(min_apart_views) != min_apart_views or min_apart_views < 1):
        raise ValueError(f"mask_repair.segment_split_min_apart_views must be a positive integer or null, got {min_apart_views}")
    st = TrainingStack.of(scene, views)
    if st is None:
        return {"segments": 0, "pieces": 0, "pixels": 0.0}
    ids, labels, thing = st.ids, st.labels, st.thing
    ins_all = scene.pseudo_instance.raw.copy()
    instance = torch.as_tensor(ins_all[ids]).long()
    instance = torch.where(thing[labels], instance, torch.zeros_like(instance))  # stuff carries no id
    edges = torch.stack([segment_edges(labels[a], instance[a], edge_px) for a in range(len(ids))])
    own_rim = edges if edge_px == 2 else torch.stack([segment_edges(labels[a], instance[a], 2)
                                                       for a in range(len(ids))])
    id_max = int(np.iinfo(ins_all.dtype).max)
    segments = pieces = pixels = 0
    for a in st.steps("splitting merged pseudo segments", progress):
        seg, seg_class = segment_index(labels[a], instance[a], thing)
        things = [s for s in range(seg_class.numel()) if bool(thing[seg_class[s]])]
        if not things:
            continue
        has_depth = st.depths[a] > 0
        pts = camera_to_world(depth_to_camera_points(st.depths[a], st.K[a]), st.c2w[a]).reshape(-1, 3)
        new_ins = instance[a].clone()
        next_id = int(new_ins.max()) + 1
        for s in things:
            mask = (seg == s) & (instance[a] > 0)
            idx = sample_pixels(mask & has_depth, ~own_rim[a], samples, seed=1000 * ids[a] + s)
            if idx.numel() < 40:
                continue
            obs = neighbour_ids(pts[idx], seg_class[s].expand(idx.numel()), labels, instance,
                                edges, st.depths, st.K, st.c2w, st.neighbours[a], depth_tol)
            seen = (obs >= 0).sum(1) >= MIN_VIEWS  # a sample no view reads cannot say which part it is
            if int(seen.sum()) < 40:
                continue
            idx, obs = idx[seen], obs[seen]
            if min_apart_views is None:
                cluster = cluster_query(obs, threshold, min_frames=MIN_VIEWS)
            else:
                cluster = cluster_by_apart_views(obs, min_apart_views)
            if cluster is None:
                continue
            n_new = int(cluster.max())
            if next_id + n_new - 1 > id_max:
                continue  # no fresh id left in the id storage: the segment stays merged
            placed = cluster >= 0
            part = split_labels(mask, idx[placed], cluster[placed])
            for c in range(1, n_new + 1):
                new_ins[part == c] = next_id
                next_id += 1
            segments += 1
            pieces += n_new
            pixels += int((part > 0).sum())
        ins_all[ids[a]] = torch.where(instance[a] > 0, new_ins,
                                      torch.as_tensor(ins_all[ids[a]]).long()).numpy().astype(ins_all.dtype)
    if segments:
        replace_training_masks(scene, scene.pseudo_semantic.raw.copy(), ins_all)
    return {"segments": segments, "pieces": pieces,
            "pixels": pixels / (len(ids) * scene.height * scene.width)}
