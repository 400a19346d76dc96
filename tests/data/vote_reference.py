"""A brute-force reference for what the other views say about a frame's pixels (the votes of
psplat/mask_repair/view_vote.py and mask_segment_vote.py, the ids of mask_segment_split.py): one
pixel and one source view at a time, with its own projection in float64 numpy, shared by the
three modules' tests."""

import numpy as np

from psplat.mask_repair.view_vote import NEAR


def _pixel_in(world, K, c2w, w, h):
    """(column, row, camera depth) of world point [3] in the camera (K [3, 3], c2w [4, 4]) of a
    w x h view, or None when it is behind NEAR or outside the image (pixel = floor)."""
    pj = c2w[:3, :3].T @ (world - c2w[:3, 3])
    if pj[2] <= NEAR:
        return None
    uj = int(np.floor(K[0, 0] * pj[0] / pj[2] + K[0, 2]))
    vj = int(np.floor(K[1, 1] * pj[1] / pj[2] + K[1, 2]))
    if not (0 <= uj < w and 0 <= vj < h):
        return None
    return uj, vj, pj[2]


def foreign_votes(labels, depths, K, c2w, target, sources, num_classes, tol):
    """-> [H, W, num_classes] int: how many of `sources` label each pixel's 3D point with each
    class (a source votes where its depth agrees within `tol`, relative; void never votes)."""
    f, h, w = labels.shape
    votes = np.zeros((h, w, num_classes), int)
    for v in range(h):
        for u in range(w):
            d = depths[target, v, u]
            if d <= 0:
                continue
            kt = K[target]
            cam = np.array([(u + 0.5 - kt[0, 2]) / kt[0, 0] * d, (v + 0.5 - kt[1, 2]) / kt[1, 1] * d, d])
            world = c2w[target, :3, :3] @ cam + c2w[target, :3, 3]
            for j in sources:
                hit = _pixel_in(world, K[j], c2w[j], w, h)
                if hit is None:
                    continue
                uj, vj, z = hit
                dj = depths[j, vj, uj]
                if dj > 0 and abs(dj - z) < tol * z and labels[j, vj, uj] > 0:
                    votes[v, u, labels[j, vj, uj]] += 1
    return votes


def foreign_ids(points, cls, semantic, instance, edges, depths, K, c2w, sources, tol):
    """-> [n, len(sources)] int: the instance id each source view gives each world point
    (points [n, 3] float64), -1 unless the point is in view, the source's depth agrees within
    `tol` (relative), its class is cls[n], its id > 0 and its pixel is not in `edges`."""
    f, h, w = semantic.shape
    out = np.full((len(points), len(sources)), -1, int)
    for n, world in enumerate(points):
        for k, j in enumerate(sources):
            hit = _pixel_in(world, K[j], c2w[j], w, h)
            if hit is None:
                continue
            uj, vj, z = hit
            dj = depths[j, vj, uj]
            if (dj > 0 and abs(dj - z) < tol * z and semantic[j, vj, uj] == cls[n]
                    and instance[j, vj, uj] > 0 and not edges[j, vj, uj]):
                out[n, k] = instance[j, vj, uj]
    return out
