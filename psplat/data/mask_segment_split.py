"""Merged thing segments that the other views hold apart are split (`data.mask_segment_split`).

A 2D segmenter often puts two touching objects of one class (two boxes on a shelf, a row of
cabinets) into one segment.  Instance ids are per frame, so one-to-one matching then teaches one
query to cover both; where most frames merge a pair, the trained queries mix the objects and
the evaluation's grouping (psplat.eval.split) can only cut them apart along the noisy line the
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
2. the samples are clustered by the share of the views seeing both in which they carry one id,
   with the grouping's own average-linkage rule (`psplat.eval.split.cluster_query`, threshold
   `threshold`): parts that the views put in one segment in more than `threshold` of the views
   stay one object;
3. each pixel of the segment takes the cluster of its nearest sample that at least 3 views read
   (image distance); the
   largest cluster keeps the id, every other one gets a fresh id of the frame.

Classes never change, stuff is never touched, and a segment the views hardly see keeps its id
(cluster_query needs 3 views per pair and 20 samples per cluster).  Test frames are untouched.
Written here: no library splits 2D segments by their 3D co-membership in other views.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

#: defaults of data.mask_segment_split_* (conf/data/*.yaml say the same; a test checks)
DEFAULT_THRESHOLD = 0.9
#: views per segment; 16 split fewer of room 0's boxes at 2x, all 63 no more (docs/data.md)
DEFAULT_VIEWS = 32
DEFAULT_SAMPLES = 256
DEFAULT_EDGE_PX = 2
#: a sample counts where at least this many views read it, and a pair where this many read both
MIN_VIEWS = 3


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
    from psplat.data.geometry import world_to_pixels
    from psplat.data.mask_view_vote import NEAR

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


def split_merged_segments(scene, views: int = DEFAULT_VIEWS, depth_tol: float = 0.03,
                          threshold: float = DEFAULT_THRESHOLD, samples: int = DEFAULT_SAMPLES,
                          edge_px: int = DEFAULT_EDGE_PX, progress: bool = False) -> dict[str, float]:
    """Split the training frames' thing segments of `scene` that the other views hold apart (in place).

    -> {"segments": number of segments split, "pieces": new segments made, "pixels": share of
    the training pixels given a new id}.  Every view reads the masks as they were before any
    split (the result does not depend on the frame order).
    """
    if views < 1:
        raise ValueError(f"data.mask_segment_split must be >= 1 (views) or null, got {views}")
    if not 0.0 < depth_tol < 1.0:
        raise ValueError(f"data.mask_vote_depth_tol must be in (0, 1), got {depth_tol}")
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"data.mask_segment_split_threshold must be in (0, 1), got {threshold}")
    if samples < 40:
        raise ValueError(f"split_merged_segments: samples must be >= 40 (two clusters of 20), got {samples}")
    if edge_px < 0:
        raise ValueError(f"split_merged_segments: edge_px must be >= 0, got {edge_px}")
    from psplat.data.geometry import camera_to_world, depth_to_camera_points
    from psplat.data.mask_segment_vote import segment_index
    from psplat.data.mask_view_vote import TrainingStack
    from psplat.data.scene_reader import replace_training_masks
    from psplat.eval.split import cluster_query, segment_edges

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
            cluster = cluster_query(obs, threshold, min_frames=MIN_VIEWS)
            if cluster is None:
                continue
            n_new = int(cluster.max())
            if next_id + n_new - 1 > id_max:
                continue  # no fresh id left in the id storage: the segment stays merged
            part = split_labels(mask, idx, cluster)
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
