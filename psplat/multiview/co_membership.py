"""Co-membership of points in unassociated 2D segments, across views.

A 3D point (a Gaussian, a back-projected pixel) seen in many frames reads one pseudo segment per
frame; segment ids are per frame, so only "same segment or not" means anything. Two points of
one object share a segment in nearly every frame that sees both; two objects that a segmenter
merges in a share m of the frames share one in about m of them. These functions turn such
observations obs [n, F] (segment index per frame, -1 = unseen) into clusters and joins:

- `segment_edges`: pixels near another segment, where a read is unreliable;
- `cluster_query`: average-linkage clusters of one set of points by co-membership;
- `piece_overlap` / `merge_pieces`: which pieces of one class are one object.

Used by the mask repair (psplat.mask_repair.segment_split, before training) and by prediction
(psplat.predict.grouping, after it). Written here: no library clusters points by co-membership
in unassociated 2D segments.
"""

from __future__ import annotations

import torch
from torch import Tensor

def segment_edges(semantic: Tensor, instance: Tensor, radius: int) -> Tensor:
    """[H, W] bool: pixels with another segment (or void) within `radius` pixels (a square box).

    Why: a boundary a few pixels off puts an object's rim Gaussians in the neighbour's segment in
    some frames, which lowers the shares of one object's pairs toward those of two merged objects;
    reading only segment interiors keeps one object's pairs near 1 (generated room 1, 2x noise:
    0.83-0.99 -> 0.95-1.00 with a 2 px rim).
    """
    from scipy.ndimage import maximum_filter, minimum_filter

    key = (semantic * (1 << 20) + instance).numpy()
    size = 2 * int(radius) + 1
    lo = minimum_filter(key, size=size, mode="nearest")
    hi = maximum_filter(key, size=size, mode="nearest")
    return torch.from_numpy(lo != hi)


def cluster_query(obs: Tensor, threshold: float, min_share: float = 0.1, min_gaussians: int = 20,
                  min_frames: int = 3, small_object_affinity: float | None = None) -> Tensor | None:
    """obs [n, F] of one query's sampled Gaussians -> [n] cluster index (0 = largest) or None (one object).

    Average linkage over 1 - affinity (pairs seen together in < min_frames frames count 0.5),
    cut at 1 - threshold; clusters under max(min_gaussians, min_share * n) Gaussians join the big
    cluster they have the highest mean affinity with; big clusters that the masks put together in
    more than `threshold` of their shared frames are joined again.  With small_object_affinity a,
    a small cluster of at least min_gaussians whose mean affinity with every big cluster is below
    a, and whose own Gaussians share a segment in more than `threshold` of their frames, is an
    object of its own (carved out after the joins): a small object (a box) that a query shares
    with a large one (a chair) is under min_share of the query, yet the masks never put it with
    the large one.
    """
    from scipy.cluster.hierarchy import fcluster, linkage

    n = obs.shape[0]
    if n < 2 * min_gaussians:
        return None
    # Each Gaussian its own piece: the pair counts (small integers, exact in float32).
    same, both = (c.float() for c in piece_overlap(obs, torch.arange(n), n))
    known = both >= min_frames
    aff = torch.where(known, same / both.clamp_min(1), torch.full_like(both, 0.5))
    iu = torch.triu_indices(n, n, 1)
    dist = (1.0 - aff)[iu[0], iu[1]].clamp_min(0).double().numpy()
    label = torch.as_tensor(fcluster(linkage(dist, "average"), 1.0 - threshold, "distance")) - 1
    sizes = torch.bincount(label)
    big = (sizes >= max(min_gaussians, min_share * n)).nonzero().flatten()
    orphans: list[int] = []  # small clusters no big cluster agrees with (small_object_affinity)
    if small_object_affinity is not None and big.numel() >= 1:
        small = ((sizes >= min_gaussians) & (sizes < max(min_gaussians, min_share * n))).nonzero().flatten()
        orphans = [c for c in small.tolist()
                   if max(float((aff * known)[label == c][:, label == b].sum()
                                / known[label == c][:, label == b].sum().clamp_min(1)) for b in big.tolist())
                   < small_object_affinity]
    if big.numel() < 2 and not orphans:
        return None
    # Small clusters (outliers, sparsely seen Gaussians) join the big cluster they agree with most.
    mean_aff = torch.stack([(aff * known)[:, label == b].sum(1) / known[:, label == b].sum(1).clamp_min(1)
                            for b in big.tolist()], dim=1)  # [n, B]
    assign = mean_aff.argmax(1)
    is_big = torch.isin(label, big)
    assign[is_big] = torch.searchsorted(big, label[is_big])
    # Join big clusters the masks put together too often (the merge rule's reading of the same
    # counts), and fold a cluster whose own Gaussians the masks put together in at most
    # `threshold` of their frames into the cluster it shares most with: by the same rule it is no
    # one object but leftovers of several (the rims of neighbours the query also covers), and
    # kept apart it would be scored as an object of its own.
    while True:
        b_n = int(assign.max()) + 1
        if b_n < 2:
            break
        onehot = torch.nn.functional.one_hot(assign, b_n).float()
        s, t = onehot.T @ same @ onehot, onehot.T @ both @ onehot
        share = s / t.clamp_min(1)
        own = share.diagonal().clone()
        share.fill_diagonal_(-1)
        a, b = divmod(int(share.argmax()), b_n)
        if float(share[a, b]) <= threshold:
            mixed = int(own.argmin())
            if float(own[mixed]) > threshold:
                break
            a, b = mixed, int(share[mixed].argmax())
        assign[assign == max(a, b)] = min(a, b)
        assign[assign > max(a, b)] -= 1
    # Orphans are carved out after the join loop, so they never change how the big clusters join.
    # An orphan whose own Gaussians share a segment in at most `threshold` of their frames is
    # leftovers, not one object (the loop's rule): it stays where it was folded.
    for c in orphans:
        mine = label == c
        if float(same[mine][:, mine].sum() / both[mine][:, mine].sum().clamp_min(1)) > threshold:
            assign[mine] = int(assign.max()) + 1
    if int(assign.max()) == 0:
        return None
    order = torch.bincount(assign).argsort(descending=True)
    return torch.argsort(order)[assign]  # 0 = largest cluster


def piece_overlap(obs: Tensor, piece: Tensor, n_pieces: int) -> tuple[Tensor, Tensor]:
    """(same [P, P], both [P, P]): over every frame, the pairs of Gaussians of pieces i and j that
    fall in one pseudo segment / that are both seen, summed (obs [N, F], piece [N], -1 = none).

    Per frame, the pieces' histograms over that frame's segments: same = H H^T, both = n n^T.
    """
    same = torch.zeros(n_pieces, n_pieces, dtype=torch.float64)
    both = torch.zeros_like(same)
    in_piece = piece >= 0
    for col in obs.T:
        m = in_piece & (col >= 0)
        if not bool(m.any()):
            continue
        segs, seg_idx = torch.unique(col[m], return_inverse=True)
        hist = torch.zeros(n_pieces, segs.shape[0], dtype=torch.float64)
        hist.index_put_((piece[m], seg_idx), torch.ones(seg_idx.shape[0], dtype=torch.float64), accumulate=True)
        n = hist.sum(1)
        same += hist @ hist.T
        both += n[:, None] * n[None]
    return same, both


def merge_pieces(same: Tensor, both: Tensor, piece_class: Tensor, threshold: float,
                 parent: Tensor | None = None) -> Tensor:
    """[P] group of each piece (its lowest piece index): pieces of one class whose Gaussian pairs
    share a pseudo segment in more than `threshold` of their co-seen frames are joined, the most
    shared pair first, the counts of a joined group summed (average linkage on pooled counts).

    parent [P] (optional): the query each piece was split from; two groups that hold pieces of
    one query are never joined, since `cluster_query` already kept them apart at its own
    threshold (the join threshold may be lower than the split's)."""
    p_n = same.shape[0]
    group = torch.arange(p_n)
    same, both = same.clone(), both.clone()
    alive = torch.ones(p_n, dtype=torch.bool)
    # holds[g, q]: group g holds a piece of query q
    holds = torch.nn.functional.one_hot(parent if parent is not None else torch.arange(p_n)).bool()
    while True:
        share = same / both.clamp_min(1)
        siblings = (holds.float() @ holds.float().T) > 0
        ok = alive[:, None] & alive[None] & (piece_class[:, None] == piece_class[None]) & ~siblings
        ok.fill_diagonal_(False)
        share = torch.where(ok, share, torch.full_like(share, -1.0))
        a, b = divmod(int(share.argmax()), p_n)
        if float(share[a, b]) <= threshold:
            break
        a, b = min(a, b), max(a, b)
        same[a] += same[b]; same[:, a] += same[:, b]  # noqa: E702 (row then column: the b-b block folds in)
        both[a] += both[b]; both[:, a] += both[:, b]  # noqa: E702
        alive[b] = False
        holds[a] |= holds[b]
        group[group == b] = a
    return group
