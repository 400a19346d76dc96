"""Where instance queries start: one 3D anchor per 2D pseudo instance mask.

The paper does not say how queries are initialised.  Spreading them over the whole cloud
(farthest-point sampling of the Gaussians) puts many on walls and floors, so an object can start
far from every query, and a query that is near two objects that are never seen in one frame can
end up owning both (the per-frame matching never penalises that).  Starting the queries at the k-means
centres of the back-projected pseudo-mask centres puts them where the things are (k-means, not
farthest-point sampling, so that the odd mask of a mislabelled wall does not get a query first), using only
training inputs (pseudo masks, sensor depth, poses).  Written here: nothing in a library does it.
"""

from __future__ import annotations

import logging
from typing import Sequence

import torch
from torch import Tensor

from psplat.core.geometry import camera_to_world, pixel_rays, world_to_pixels

log = logging.getLogger("psplat")


def frame_depth(scene, i: int) -> Tensor:
    """[H, W] depth of frame i: the sensor's, or (no depth) the scene's sparse points splatted to
    their nearest pixel (the nearest point per pixel, 0 elsewhere), so masks still get 3D centres."""
    if getattr(scene, "has_depth", True):
        return scene.depths[i]
    h, w = scene.height, scene.width
    out = torch.zeros(h * w)
    points = getattr(scene, "points", None)
    if points is None or points.shape[0] == 0:
        return out.view(h, w)
    u, v, z, ok = world_to_pixels(points, scene.c2w[i], scene.K[i], w, h, near=1e-3)
    pix, zs = v[ok] * w + u[ok], z[ok].float()
    out.fill_(float("inf")).scatter_reduce_(0, pix, zs, reduce="amin")
    return torch.where(torch.isinf(out), torch.zeros_like(out), out).view(h, w)


MAX_ANCHOR_FRAMES = 300  # a real scan has thousands of frames; a few hundred place the anchors


def anchor_frames(frame_ids: Sequence[int], max_frames: int = MAX_ANCHOR_FRAMES) -> list[int]:
    """frame_ids thinned evenly to at most max_frames (the frames anchors are taken from)."""
    frame_ids = list(frame_ids)
    step = -(-len(frame_ids) // max_frames) if frame_ids else 1
    return frame_ids[::max(step, 1)]


def mask_anchors(scene, frame_ids: Sequence[int], thing_ids: Sequence[int], min_pixels: int = 20
                 ) -> tuple[Tensor, Tensor, Tensor]:
    """(centres [K, 3], class ids [K], frame ids [K]) of the pseudo thing-instance masks.

    One centre per (frame, pseudo instance id) over the mask's pixels whose pseudo class is a
    thing and whose depth is valid (`frame_depth`); the per-axis median, so boundary pixels that
    fall on the background do not drag it; its class is the mask's majority pseudo class.  Masks
    with fewer than min_pixels such pixels are skipped (without depth: min_pixels // 10, as the
    sparse points cover few pixels).
    """
    things = torch.as_tensor(list(thing_ids), dtype=torch.long)
    sparse = not getattr(scene, "has_depth", True)
    need = max(min_pixels // 10, 3) if sparse else min_pixels
    centres, classes, frames = [], [], []
    for i in frame_ids:
        depth = frame_depth(scene, i)
        inst, sem = scene.pseudo_instance[i], scene.pseudo_semantic[i]
        ok = (depth > 0) & (inst > 0) & torch.isin(sem, things)
        if not ok.any():
            continue
        rays = pixel_rays(scene.height, scene.width, scene.K[i])
        for j in torch.unique(inst[ok]).tolist():
            m = ok & (inst == j)
            if int(m.sum()) < need:
                continue
            pts = camera_to_world(rays[m] * depth[m, None], scene.c2w[i])
            centres.append(pts.median(dim=0).values)
            classes.append(int(torch.mode(sem[m]).values))
            frames.append(int(i))
    if not centres:
        return torch.zeros(0, 3), torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long)
    return torch.stack(centres), torch.tensor(classes), torch.tensor(frames)


def pseudo_mask_centres(scene, frame_ids: Sequence[int], thing_ids: Sequence[int],
                        min_pixels: int = 20) -> Tensor:
    """[K, 3] world centres of the pseudo thing-instance masks (see `mask_anchors`)."""
    return mask_anchors(scene, frame_ids, thing_ids, min_pixels)[0]


def kmeans_centres(anchors: Tensor, k: int, seed: int = 0) -> Tensor:
    """anchors [K, 3] (K >= k) -> [k, 3] k-means centres (scipy's kmeans2, k-means++ seeding)."""
    import numpy as np
    from scipy.cluster.vq import kmeans2

    if anchors.shape[0] < k:
        raise ValueError(f"need at least {k} anchors for {k} queries, got {anchors.shape[0]}")
    centres, _ = kmeans2(anchors.detach().cpu().double().numpy(), k, minit="++",
                         seed=np.random.default_rng(seed))
    return torch.from_numpy(centres).float()


# ----------------------------------------------------------------------------- head.num_queries=auto

AUTO_RADIUS_M = 0.4  # anchors of one class closer than this (single linkage) are one object
AUTO_MARGIN = 1.2  # queries = ceil(margin x estimate): a few spare queries, not twice as many
AUTO_MIN_QUERIES = 4
AUTO_FALLBACK = 24  # the former hand-set default, when nothing can be counted


def visible_frames(scene, points: Tensor, frame_ids: Sequence[int], tol: float = 0.3) -> Tensor:
    """[M] int: in how many frames each world point of points [M, 3] is in view and not hidden
    (depth at its pixel at least its z - tol; without depth: in the frustum, in front)."""
    points = points.double()
    n = torch.zeros(points.shape[0], dtype=torch.long)
    for i in frame_ids:
        u, v, z, ok = world_to_pixels(points, scene.c2w[i], scene.K[i], scene.width, scene.height, near=0.05)
        if getattr(scene, "has_depth", True) and ok.any():
            d = scene.depths[i].double()[v[ok], u[ok]]
            hidden = (d > 0) & (d < z[ok] - tol)
            ok[ok.clone()] = ~hidden
        n += ok.long()
    return n


def estimate_instance_count(scene, centres: Tensor, classes: Tensor, frames: Tensor,
                            radius: float = AUTO_RADIUS_M, seen_share: float = 0.25,
                            together_share: float = 0.15) -> int:
    """Number of thing instances in the scene from the mask anchors (`mask_anchors`).

    Per pseudo class, single-linkage clusters of the anchors cut at `radius` metres (scipy).  A
    cluster counts when masks of it appear in at least `seen_share` of the training frames that
    see its centre (`visible_frames`), so one-off masks (a flipped class, a fragment) do not
    count; and it counts k times when at least `together_share` of its frames hold k of its masks
    at once (single linkage chains neighbours of one class together; frames seeing them side by
    side separate them again).  Written here: no library estimates it.
    """
    import numpy as np
    from scipy.cluster.hierarchy import fcluster, linkage

    if centres.shape[0] == 0:
        return 0
    X, cls, frm = centres.double().numpy(), classes.numpy(), frames.numpy()
    clusters = []  # (frames of its masks, median centre)
    for c in np.unique(cls):
        idx = np.where(cls == c)[0]
        labels = np.ones(1, int) if len(idx) == 1 else fcluster(linkage(X[idx], "single"), radius, "distance")
        for lab in np.unique(labels):
            members = idx[labels == lab]
            if len(np.unique(frm[members])) >= 2:
                clusters.append((frm[members], np.median(X[members], axis=0)))
    if not clusters:
        return 0
    visible = visible_frames(scene, torch.from_numpy(np.stack([c for _, c in clusters])),
                             anchor_frames(scene.train_ids))
    count = 0
    for (seen, _), n_visible in zip(clusters, visible.tolist()):
        n_seen = len(np.unique(seen))
        if n_seen < seen_share * n_visible:
            continue
        per_frame = np.bincount(seen)
        count += max(k for k in range(1, per_frame.max() + 1)
                     if k == 1 or (per_frame >= k).sum() >= max(2, together_share * n_seen))
    return int(count)


def max_thing_segments(scene, frame_ids: Sequence[int], thing_ids: Sequence[int]) -> tuple[int, int]:
    """(most thing segments in one frame, that frame's index) over the pseudo masks."""
    things = torch.as_tensor(list(thing_ids), dtype=torch.long)
    best, where = 0, -1
    for i in frame_ids:
        inst = scene.pseudo_instance[i]
        n = len(torch.unique(inst[(inst > 0) & torch.isin(scene.pseudo_semantic[i], things)]))
        if n > best:
            best, where = n, int(i)
    return best, where


def resolve_num_queries(num_queries, scene, anchors: tuple[Tensor, Tensor, Tensor]) -> int:
    """head.num_queries: an int as given, or 'auto' = ceil(AUTO_MARGIN x estimated instances), at
    least the most thing segments one training frame holds.

    Logs the estimate; warns when a training frame holds more thing segments than queries (the
    per-frame matching then leaves segments unmatched).
    """
    import math

    thing_ids = scene.classes.thing_ids
    most, frame = max_thing_segments(scene, scene.train_ids, thing_ids)
    if num_queries == "auto":
        est = estimate_instance_count(scene, *anchors)
        if est == 0:  # no anchor has a 3D centre (no depth, no sparse points): nothing to count
            num_queries = max(AUTO_FALLBACK, most)
            log.warning("head.num_queries=auto: no pseudo-mask anchor has depth (no depth, no sparse "
                        "points) -> %d queries (the former default); set head.num_queries to override",
                        num_queries)
        else:
            num_queries = max(AUTO_MIN_QUERIES, math.ceil(AUTO_MARGIN * est), most)
            log.info("head.num_queries=auto: %d thing instances estimated from %d pseudo-mask anchors "
                     "-> %d queries", est, anchors[0].shape[0], num_queries)
    elif isinstance(num_queries, str):
        raise ValueError(f"head.num_queries must be an integer or 'auto', got '{num_queries}'")
    num_queries = int(num_queries)
    if most > num_queries:
        log.warning("frame %s holds %d thing segments but there are only %d queries "
                    "(head.num_queries): raise it or use head.num_queries=auto",
                    scene.frame_names[frame], most, num_queries)
    return num_queries
