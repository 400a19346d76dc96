"""Pseudo semantic labels voted across the training views (`mask_repair.view_vote`).

A 2D segmenter errs per frame: a whole segment takes the wrong class in one frame (table ->
cabinet), a boundary wobbles by a few pixels, a segment is missed.  Those errors are nearly
independent from frame to frame, while the scene is one.  With sensor depth and poses each pixel
is a 3D point, and the other views that see that point say what it is: the majority over the
frame's own label and its neighbours' labels at the point's projections is far more often right
than the frame's label alone (generated room 3, training frames, after the depth check: 9.7 % of
the labelled pixels wrong at the default noise, 2.6 % after the vote; 17.9 % -> 4.7 % at twice
the noise, 16 views; docs/robustness.md).

What the vote changes (training copy only; the `pseudo/` figures keep scoring the masks as read):

* the semantic label of every pixel with depth that at least one view (its own included) labels:
  it becomes the majority class (ties to the lower class id); void pixels that the neighbours
  label are filled in;
* the instance id is kept only where the voted class is a thing class: a thing segment's pixels
  the views call stuff leave the instance loss.  Instance ids are per frame (not associated
  across frames), so they are not voted.

A neighbour's pixel votes only when it sees the same surface: its sensor depth at the projection
agrees with the point's depth in that camera within `depth_tol` (relative), which keeps an
occluder's label from voting for what it hides.  Pixels without depth keep their label.

Neighbours are the `views` most similar cameras (position plus viewing direction,
`psplat.multiview.exposure.neighbours`), so the cost is views x frames x pixels projections.
Written here: no library votes labels across RGB-D views.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch
from torch import Tensor

from psplat.core.geometry import camera_to_world, depth_to_camera_points, world_to_pixels
from psplat.data.scene_reader import replace_training_masks
from psplat.multiview.exposure import neighbours

log = logging.getLogger("psplat")

#: points nearer than this to a neighbour camera (metres) are not projected into it
NEAR = 0.05


@dataclass
class TrainingStack:
    """The training frames' labels, depths and cameras, and each frame's voting neighbours:
    what the per-pixel vote and the segment vote (mask_segment_vote.py) both read."""

    ids: list[int]  # scene frame index of each stack row
    labels: Tensor  # [T, H, W] int64 pseudo classes
    depths: Tensor  # [T, H, W] metres
    K: Tensor  # [T, 3, 3]
    c2w: Tensor  # [T, 4, 4]
    thing: Tensor  # [num_classes] bool
    neighbours: list[list[int]]  # per row: the `views` most similar rows

    @property
    def num_classes(self) -> int:
        return self.thing.numel()

    @classmethod
    def of(cls, scene, views: int) -> "TrainingStack | None":
        """None with fewer than two training frames (nothing to vote)."""
        ids = [int(i) for i in scene.train_ids]
        if len(ids) < 2:
            return None
        labels = scene.pseudo_semantic[ids]
        thing_ids = [int(c) for c in scene.classes.thing_ids]
        thing = torch.zeros(max([int(labels.max()), *thing_ids]) + 1, dtype=torch.bool)
        thing[thing_ids] = True
        c2w = scene.c2w[ids]
        return cls(ids, labels, scene.depths[ids], scene.K[ids], c2w, thing, neighbours(c2w, views).tolist())

    def steps(self, desc: str, progress: bool):
        """Row indices, under a tqdm bar when `progress`."""
        steps = range(len(self.ids))
        if progress:
            from tqdm import tqdm

            steps = tqdm(steps, desc=desc, unit="frame", leave=False)
        return steps


def view_votes(labels: Tensor, depths: Tensor, K: Tensor, c2w: Tensor, target: int,
               sources: list[int], num_classes: int, depth_tol: float) -> Tensor:
    """The other views' labels at frame `target`'s pixels: [H*W, num_classes] int32 counts.

    labels [F, H, W] int64 class ids (0 = void), depths [F, H, W] metres (0 = no depth),
    K [F, 3, 3], c2w [F, 4, 4]; sources: the frames that vote (the target's own label is not
    counted). Pixels without depth get no votes; void labels never vote.
    """
    h, w = labels.shape[-2:]
    d = depths[target]
    has_depth = d.reshape(-1) > 0
    votes = torch.zeros(h * w, num_classes, dtype=torch.int32)
    pts = camera_to_world(depth_to_camera_points(d, K[target]), c2w[target]).reshape(-1, 3)[has_depth]
    rows = torch.arange(h * w)[has_depth]
    for j in sources:
        u, v, z, in_view = world_to_pixels(pts, c2w[j], K[j], w, h, NEAR)
        u, v = u.clamp(0, w - 1), v.clamp(0, h - 1)
        dj = depths[j][v, u].double()
        lj = labels[j][v, u]
        ok = in_view & (dj > 0) & ((dj - z).abs() < depth_tol * z) & (lj > 0)
        flat = rows[ok] * num_classes + lj[ok]
        votes.view(-1).index_add_(0, flat, torch.ones_like(flat, dtype=torch.int32))
    return votes


def vote_frame(labels: Tensor, depths: Tensor, K: Tensor, c2w: Tensor, target: int,
               sources: list[int], num_classes: int, depth_tol: float) -> Tensor:
    """The voted semantic map of frame `target`: [H, W] int64.

    labels [F, H, W] int64 class ids (0 = void), depths [F, H, W] metres (0 = no depth),
    K [F, 3, 3], c2w [F, 4, 4]; sources: the frames that vote besides the target itself.
    """
    h, w = labels.shape[-2:]
    own = labels[target].reshape(-1)
    has_depth = depths[target].reshape(-1) > 0
    votes = view_votes(labels, depths, K, c2w, target, sources, num_classes, depth_tol)
    lab = own > 0
    votes[torch.arange(h * w)[lab], own[lab]] += 1
    voted = votes.argmax(dim=1)  # ties -> the lower class id
    keep_own = ~has_depth | (votes.sum(dim=1) == 0)
    voted[keep_own] = own[keep_own]
    return voted.reshape(h, w)


def vote_pseudo_masks(scene, views: int, depth_tol: float, progress: bool = False
                      ) -> dict[str, float]:
    """Replace the training frames' pseudo masks of `scene` by their voted copies (in place).

    -> {"relabelled": share of the training frames' pixels whose class changed,
        "filled": share that were void and now carry a class}.
    Test frames are left alone (their masks never reach training).  Without depth nothing is
    voted (the caller logs it).
    """
    if views < 1:
        raise ValueError(f"mask_repair.view_vote must be >= 1 or null, got {views}")
    if not 0.0 < depth_tol < 1.0:
        raise ValueError(f"mask_repair.vote_depth_tol must be in (0, 1), got {depth_tol}")

    st = TrainingStack.of(scene, views)
    if st is None:
        return {"relabelled": 0.0, "filled": 0.0}
    ids, labels, thing = st.ids, st.labels, st.thing
    sem_all = scene.pseudo_semantic.raw.copy()
    ins_all = scene.pseudo_instance.raw.copy()
    changed = filled = 0
    for a in st.steps("voting pseudo labels", progress):
        voted = vote_frame(labels, st.depths, st.K, st.c2w, a, st.neighbours[a], st.num_classes, depth_tol)
        old = labels[a]
        changed += int((voted != old).sum())
        filled += int(((old == 0) & (voted > 0)).sum())
        i = ids[a]
        sem_all[i] = voted.numpy().astype(sem_all.dtype)  # every voted id is one of the stack's ids
        ins_all[i][~thing[voted].numpy()] = 0  # ids stay only where the voted class is a thing
    replace_training_masks(scene, sem_all, ins_all)
    total = len(ids) * scene.height * scene.width
    return {"relabelled": changed / total, "filled": filled / total}

