"""Split and join queries by how their Gaussians sit in the training pseudo masks.

`eval.gaussian_grouping` (a threshold t; null = off; it replaces `eval.merge_split_queries`).
Two touching objects of one class often end up in one query (the masks of many frames merge
them, and one-to-one matching then teaches one query to cover both), and one object sometimes
ends up in two.  The masks that separate the objects, and keep the pieces together, are still
there, so after training:

1. every Gaussian is projected into the training frames, kept where it is visible (its depth
   within 5 % of the rendered depth), and reads the pseudo segment (class, id) under it:
   `pseudo_segments_seen` -> obs [N, F], -1 where unseen or not a thing segment;
2. for each query, the affinity of two of its Gaussians is the share of the frames seeing both
   in which they fall in the same segment (ids are per frame, so only "same or not" means
   anything).  Pieces of one object: ~0.9-1.0; two objects merged by the masks in a share m of
   the frames: ~m;
3. average-linkage clustering (scipy) of that affinity, cut where the average affinity between
   clusters falls under t; clusters of at least `min_share` of the query's observed Gaussians
   (and `min_gaussians`) that the masks put together in at most t of their shared frames are
   separate objects (`cluster_query`).  The largest keeps the query, each other one becomes a
   new query column; the query's other Gaussians (unseen, or not sampled) follow their nearest
   clustered one;
4. every piece takes the class its own Gaussians vote for, and pieces of one class from
   different queries whose Gaussian pairs share a segment in more than the join threshold
   (`eval.grouping_join`, default t) of their co-seen frames are joined (`piece_overlap`,
   `merge_pieces`); pieces split from one query stay apart.

So parts that the masks put in one segment in more than t of the frames are one object,
otherwise two.  With `eval.grouping_edge_px` a Gaussian's segment is read only where no other
segment lies within that many pixels (`segment_edges`): a boundary a few pixels off otherwise
puts one object's rim in its neighbour's segment often enough to look like two objects.

Written here: no library clusters Gaussians by co-membership in unassociated 2D segments.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from psplat.core.geometry import world_to_pixels
from psplat.data.views import device_view
from psplat.multiview.co_membership import cluster_query, merge_pieces, piece_overlap, segment_edges
from psplat.predict.fusion import query_classes

#: relative depth tolerance of the visibility test (Gaussian centre vs rendered depth)
DEPTH_TOL = 0.05


@dataclass
class QuerySplit:
    """owner [N] the query column each Gaussian's own-query probability moves to (-1: stays);
    source [N] that Gaussian's own (argmax) query; parent [Q + S] the original query of each column."""

    owner: Tensor
    source: Tensor
    parent: Tensor


@torch.no_grad()
def pseudo_segments_seen(module, scene, frame_ids: list[int], thing_ids: Tensor, means: Tensor,
                         edge_px: int = 0) -> Tensor:
    """[N, F] the pseudo thing segment (class * 2^20 + id) under each Gaussian centre in each frame
    where it is visible; -1 elsewhere (off-image, occluded, stuff or void, or within `edge_px`
    pixels of another segment: `segment_edges`)."""
    obs = torch.full((means.shape[0], len(frame_ids)), -1, dtype=torch.long)
    things = thing_ids.cpu()
    pts = means.detach().cpu().double()
    for k, i in enumerate(frame_ids):
        view = device_view(scene, i, module.device)
        depth = module.render(view, heads=())["depth"].cpu()
        h, w = depth.shape
        u, v, z, ok = world_to_pixels(pts, view["c2w"].cpu(), view["K"].cpu(), w, h, near=1e-3)
        uc, vc = u.clamp(0, w - 1), v.clamp(0, h - 1)
        ok &= (z - depth[vc, uc].double()).abs() < DEPTH_TOL * z
        sem_map, ins_map = scene.pseudo_semantic[i].cpu().long(), scene.pseudo_instance[i].cpu().long()
        sem, ins = sem_map[vc, uc], ins_map[vc, uc]
        ok &= torch.isin(sem, things) & (ins > 0)
        if edge_px > 0:
            ok &= ~segment_edges(sem_map, ins_map, edge_px)[vc, uc]
        obs[ok, k] = sem[ok] * (1 << 20) + ins[ok]
    return obs


@dataclass
class QueryGroups:
    """What `group_queries` found: the split (None: nothing split) and merged_to [Q + S] (each
    column's group, its lowest column; columns never merged map to themselves)."""

    split: QuerySplit | None
    merged_to: Tensor

    #: file of a run folder holding the grouping its evaluation used (viewer, edit, export read it)
    FILE = "object_groups.pt"

    def subset(self, keep: Tensor) -> "QueryGroups":
        """The grouping of the Gaussians kept by `keep` [N] bool (an edit): columns, and so object
        ids, stay as they were."""
        if self.split is None:
            return self
        keep = keep.to(self.split.owner.device)
        return QueryGroups(QuerySplit(self.split.owner[keep], self.split.source[keep], self.split.parent),
                           self.merged_to)

    def save(self, path: str | Path, num_gaussians: int, num_queries: int) -> None:
        """Write the grouping with the counts it was made for (`load` checks them)."""
        s = self.split
        torch.save({"num_gaussians": int(num_gaussians), "num_queries": int(num_queries),
                    "merged_to": self.merged_to.cpu(),
                    "split": None if s is None else {"owner": s.owner.cpu(), "source": s.source.cpu(),
                                                     "parent": s.parent.cpu()}}, path)

    @classmethod
    def load(cls, path: str | Path, num_gaussians: int, num_queries: int) -> "QueryGroups":
        """Read `save`'s file; a grouping made for another Gaussian or query count is an error
        (the checkpoint was replaced after the evaluation that wrote it)."""
        raw = torch.load(path, map_location="cpu", weights_only=True)
        if (raw["num_gaussians"], raw["num_queries"]) != (int(num_gaussians), int(num_queries)):
            raise ValueError(f"{path}: a grouping of {raw['num_gaussians']} Gaussians / {raw['num_queries']} "
                             f"queries, the checkpoint has {num_gaussians} / {num_queries}; delete the file "
                             "to list the queries as objects")
        s = raw["split"]
        return cls(None if s is None else QuerySplit(s["owner"], s["source"], s["parent"]), raw["merged_to"])


def columns_to_objects(instance: Tensor, merged_to: Tensor) -> Tensor:
    """[...] rendered column ids (0 = none) -> object ids: each column's group (`merged_to` [C],
    its lowest column) + 1."""
    merged_to = merged_to.to(instance.device)
    return torch.where(instance > 0, merged_to[(instance - 1).clamp_min(0)] + 1, instance)


@contextmanager
def grouped_instance_head(module, groups: "QueryGroups | None"):
    """Within the block the module's instance head renders one column per grouped query column
    (the split's `SplitInstanceHead`); map rendered column ids with `groups.merged_to` to get
    objects.  No split: the head is left as it is."""
    if groups is None or groups.split is None:
        yield module
        return
    inner = module.heads["instance"]
    module.heads["instance"] = SplitInstanceHead(inner, groups.split)
    try:
        yield module
    finally:
        module.heads["instance"] = inner


@torch.no_grad()
def group_queries(module, scene, frame_ids: list[int], thing_ids: Tensor, threshold: float,
                  max_gaussians: int = 1500, seed: int = 0, edge_px: int = 0,
                  join_threshold: float | None = None, small_object_affinity: float | None = None
                  ) -> QueryGroups:
    """Split queries owning two objects, then join pieces of one thing class that are one object
    (module docstring).  Each piece's class is the 3D vote of its own Gaussians
    (`psplat.predict.fusion.query_classes`), so a query over a chair and a cabinet splits into a
    chair piece and a cabinet piece.
    """
    from scipy.spatial import cKDTree

    head = module.heads["instance"]
    geom = module.base.activate(module.params)
    source = (head.gaussian_labels(module.params, geom)["instance_query"] - 1).cpu()
    obs = pseudo_segments_seen(module, scene, frame_ids, thing_ids, geom.means, edge_px)
    seen_enough = (obs >= 0).sum(1) >= 3
    means = geom.means.detach().cpu()
    owner = torch.full_like(source, -1)
    q_n = int(head.num_queries)
    parent = list(range(q_n))
    g = torch.Generator().manual_seed(seed)
    for q in range(q_n):
        members = (source == q).nonzero().flatten()
        sampled = members[seen_enough[members]]
        if sampled.numel() > max_gaussians:
            sampled = sampled[torch.randperm(sampled.numel(), generator=g)[:max_gaussians]]
        if sampled.numel() == 0:
            continue
        cluster = cluster_query(obs[sampled], threshold, small_object_affinity=small_object_affinity)
        if cluster is None:
            continue
        # Every member follows its nearest clustered Gaussian (scipy's k-d tree).
        _, nearest = cKDTree(means[sampled].numpy()).query(means[members].numpy())
        piece = cluster[torch.as_tensor(nearest)]
        for c in range(1, int(cluster.max()) + 1):
            owner[members[piece == c]] = len(parent)
            parent.append(q)
    split = None if len(parent) == q_n else QuerySplit(owner=owner, source=source, parent=torch.as_tensor(parent))
    column_head = head if split is None else SplitInstanceHead(head, split)
    column_class = query_classes(module.heads["semantic"], column_head, module.params, geom, thing_ids).cpu()
    column = torch.where(owner >= 0, owner, source)  # each Gaussian's column after the split
    same, both = piece_overlap(obs, column, len(parent))
    join = float(threshold if join_threshold is None else join_threshold)
    return QueryGroups(split=split, merged_to=merge_pieces(same, both, column_class, join,
                                                           parent=torch.as_tensor(parent)))


class SplitInstanceHead(nn.Module):
    """An instance head whose split queries' Gaussians render into their own columns (evaluation only).

    For a Gaussian moved to column c, its own query's probability goes to c and its own column
    gets 0; every other column is the head's.  Renders then have Q + S query channels.
    """

    key = "instance"

    def __init__(self, head, split: QuerySplit):
        super().__init__()
        self.inner = head
        self.split = split
        self.num_queries = int(split.parent.shape[0])
        self.thing_ids = head.thing_ids

    def _moved(self, labels: Tensor, rows: Tensor) -> Tensor:
        """labels [M, Q] of Gaussians `rows` [M] -> [M, Q + S]."""
        extra = labels.new_zeros(labels.shape[0], self.num_queries - labels.shape[1])
        out = torch.cat([labels, extra], dim=1)
        to = self.split.owner.to(rows.device)[rows]
        m = to >= 0
        if bool(m.any()):
            r = m.nonzero().flatten()
            src = self.split.source.to(rows.device)[rows][r]
            out[r, to[r]] = labels[r, src]
            out[r, src] = 0.0
        return out

    def gaussian_channels(self, params, geom, ids: Tensor) -> Tensor:
        return self._moved(self.inner.gaussian_channels(params, geom, ids), ids)

    def gaussian_instance_labels(self, means: Tensor, feat: Tensor) -> Tensor:
        labels = self.inner.gaussian_instance_labels(means, feat)
        return self._moved(labels, torch.arange(labels.shape[0], device=labels.device))

    def gaussian_labels(self, params, geom) -> dict[str, Tensor]:
        return {"instance_query": self.gaussian_instance_labels(geom.means, params["ins_feat"]).argmax(-1) + 1}

    def decode(self, blended: Tensor) -> dict[str, Tensor]:
        return self.inner.decode(blended)

    def refine(self, maps: dict[str, Tensor]) -> None:
        self.inner.refine(maps)  # per column, so the split columns are filtered like the rest
