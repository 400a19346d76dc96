"""After training: render the held-out views -> fuse -> score -> export.

The only place besides `psplat.eval.cli` that reads ground-truth labels; it runs after
`trainer.fit` has returned, and takes an `EvalConfig`, never the Hydra tree.

    metrics, panels = evaluate_run(module, scene, run_dir, ecfg)

renders, fuses, scores and exports *frame by frame*: a frame is rendered, its fused labels and
photometric figures are added to running counts (`psplat.eval.accumulate.SceneCounts`,
exactly the stacked metrics), its renders/ picture and predictions/ maps are written, and it is
dropped; only the `eval.panel_frames` frames of the panels are kept.  Memory does not grow with
the number of scored frames.  The scene-level small-segment rule (`eval.min_segment_frac`) is
known only after the last frame: the frames holding a dropped segment have their predictions/
maps rewritten then.

For small scenes and tools that want the maps in memory:

    frames = render_frames(module, scene, ecfg)           # maps per frame, fused, on the CPU
    metrics, labels = score(frames, scene, ecfg)     # the same figures from the list
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

from psplat.core.ply import write_gaussian_ply
from psplat.core.viz import PANOPTIC_PANEL_CAPTIONS, captioned_panel, colorize_labels, save_png, to_uint8, view_panel
from psplat.data.views import device_view, scene_view
from psplat.eval.config import EvalConfig
from psplat.eval.accumulate import SceneCounts, is_segment
from psplat.eval.export import ExportWriter, read_export_frame
from psplat.eval.metrics import METRIC_KEYS
from psplat.eval.protocols import LabelMap, PanopticReconTally
from psplat.heads.query_init import anchor_frames
from psplat.losses.photometric import psnr, ssim
from psplat.predict.fusion import (
    merge_split_queries,
    mixed_queries,
    panoptic_fusion,
    pseudo_mask_co_ownership,
    query_class_fusion,
    query_class_histogram,
    query_classes,
)
from psplat.predict.grouping import QueryGroups, columns_to_objects, group_queries, grouped_instance_head

#: maps kept per rendered frame (the rest, e.g. the projection, is dropped right away)
KEEP = ("rgb", "depth", "alpha", "semantic", "instance", "panoptic_semantic", "panoptic_instance")


def is_panoptic(module) -> bool:
    """Panoptic fusion needs a semantic and an instance head."""
    return "semantic" in module.heads and "instance" in module.heads


# ---------------------------------------------------------------------- render -> fuse
def object_groups(module, scene, ecfg: EvalConfig):
    """The evaluation's grouping of the instance queries into objects (`eval.gaussian_grouping`,
    `psplat.predict.grouping.group_queries`): a QueryGroups, or None when the rule is off or the
    module has no panoptic heads."""
    if not (is_panoptic(module) and ecfg.gaussian_grouping is not None):
        return None
    module.eval()
    thing_ids = torch.as_tensor(scene.classes.thing_ids, device=module.device)
    return group_queries(module, scene, anchor_frames(scene.train_ids, MERGE_MAX_FRAMES), thing_ids,
                         float(ecfg.gaussian_grouping), edge_px=int(ecfg.grouping_edge_px),
                         join_threshold=ecfg.grouping_join,
                         small_object_affinity=ecfg.grouping_small_object_affinity)


def render_frames(module, scene, ecfg: EvalConfig, groups=None) -> list[dict]:
    """Render every scored frame and fuse panoptic labels; returns small per-frame maps on the CPU
    (all of them: for small scenes and tools; `iter_frames` yields them one by one).

    With `eval.gaussian_grouping` (or a grouping given as `groups`, e.g. the one an edited run
    inherited), queries owning two objects render as two for the duration of this call and
    pieces of one object are joined (`psplat.predict.grouping`); that grouping replaces
    `eval.merge_split_queries`.  The module is left as it was.
    """
    with contextlib.closing(iter_frames(module, scene, ecfg, groups)) as frames:
        return [maps for _, maps in frames]


def iter_frames(module, scene, ecfg: EvalConfig, groups=None) -> Iterator[tuple[int, dict]]:
    """Yields (frame index, fused maps on the CPU) for every scored frame (see render_frames).

    A generator: the grouped head is worn until it is exhausted or closed."""
    module.eval()
    if groups is None:
        groups = object_groups(module, scene, ecfg)
    if groups is None:
        yield from _iter_frames(module, scene, ecfg)
        return
    ecfg = dataclasses.replace(ecfg, merge_split_queries=None)
    with grouped_instance_head(module, groups):
        yield from _iter_frames(module, scene, ecfg, groups.merged_to)


def _iter_frames(module, scene, ecfg: EvalConfig, merged_to=None) -> Iterator[tuple[int, dict]]:
    """iter_frames' loop; merged_to [Q] (a grouping found before) is used as the merge rule's."""
    device = module.device
    thing_ids = torch.as_tensor(scene.classes.thing_ids, device=device)
    panoptic = is_panoptic(module)
    if panoptic and ecfg.fusion == "query_class":
        geom = module.base.activate(module.params)
        q_class = query_classes(module.heads["semantic"], module.heads["instance"], module.params, geom,
                                thing_ids)
    mixed = None  # rules read off the training frames (eval.merge_split_queries, mixed_query_share)
    if panoptic and (ecfg.merge_split_queries is not None or ecfg.mixed_query_share is not None):
        merged, mixed = training_frame_rules(module, scene, ecfg, thing_ids,
                                                q_class if ecfg.fusion == "query_class" else None)
        merged_to = merged if merged is not None else merged_to
    for i in ecfg.frame_ids(scene):
        view = device_view(scene, i, device)
        with torch.no_grad():
            maps = module.render(view)
        if panoptic and ecfg.fusion == "query_class":
            sem, ins = query_class_fusion(maps["semantic"], maps["instance_probs"], q_class, thing_ids, mixed)
        elif panoptic:
            sem, ins = panoptic_fusion(maps["semantic"], maps["instance"], thing_ids)
        if panoptic:
            if merged_to is not None:
                ins = columns_to_objects(ins, merged_to)
            maps["panoptic_semantic"], maps["panoptic_instance"] = sem, ins
        yield i, {k: maps[k].cpu() for k in KEEP if k in maps}


#: training frames rendered to find split queries (thinned evenly above this; a scan has thousands)
MERGE_MAX_FRAMES = 100


@torch.no_grad()
def training_frame_rules(module, scene, ecfg: EvalConfig, thing_ids, q_class=None):
    """(merged_to [Q] or None, mixed [Q] bool or None): the fusion rules read off the training frames.

    Renders the training frames (training inputs only: pseudo masks, no ground truth).
    merged_to (`eval.merge_split_queries`): each query's group, the lowest query of it
    (`psplat.predict.fusion.merge_split_queries`); mixed (`eval.mixed_query_share`): queries whose
    thing pixels are split between two classes (`psplat.predict.fusion.mixed_queries`).
    q_class: each query's class (query_class fusion); None = the class its pixels mostly get.
    """
    ids = anchor_frames(scene.train_ids, MERGE_MAX_FRAMES)
    device = module.device
    n_q = module.heads["instance"].num_queries
    n_cls = int(scene.classes.num_classes) + 1
    # Both tallies are sums over frames: added frame by frame, no frame's maps are kept.
    hist, together, apart = torch.zeros(n_q, n_cls), torch.zeros(n_q, n_q), torch.zeros(n_q, n_q)
    for i in ids:
        maps = module.render(device_view(scene, i, device))
        q_map = maps["instance_probs"].argmax(-1).cpu()
        hist += query_class_histogram([q_map], [maps["semantic"].cpu()], thing_ids.cpu(), n_q, n_cls)
        if ecfg.merge_split_queries is not None:
            t, a = pseudo_mask_co_ownership([q_map], [scene.pseudo_semantic[i]], [scene.pseudo_instance[i]],
                                            thing_ids, n_q)
            together += t
            apart += a
    if q_class is None:  # pixel fusion: a query's class = the semantic class of most of its pixels
        q_class = hist.argmax(-1)
    mixed = None if ecfg.mixed_query_share is None else mixed_queries(hist, float(ecfg.mixed_query_share))
    merged_to = None
    if ecfg.merge_split_queries is not None:
        # A mixed query is more than one object: it joins no group (its class is per pixel).
        cls = q_class.cpu().clone()
        if mixed is not None:
            cls[mixed] = -1 - torch.arange(int(mixed.sum()))
        merged_to = merge_split_queries(together, apart, cls, float(ecfg.merge_split_queries))
    return merged_to, mixed


# ---------------------------------------------------------------------- score
class FrameScorer:
    """Photometric and panoptic figures of the scored frames, added one frame at a time.

    Renders and pseudo masks are scored against the ground truth (read per frame through the
    scene) with `SceneCounts`; `result()` gives what the stacked scoring of all frames gave."""

    def __init__(self, scene, ecfg: EvalConfig, panoptic: bool = True):
        self.scene, self.ecfg, self.panoptic = scene, ecfg, panoptic
        self.psnr: list[float] = []
        self.ssim: list[float] = []
        self.ours, self.pseudo = SceneCounts(), SceneCounts()
        # the same frames under the PanopticRecon++ rules (the paper's Table I protocol), keys
        # test/panopticrecon/<k>; the label map is the identity of the scene's classes
        self.pr_ours = PanopticReconTally(LabelMap.from_classes(scene.classes), ecfg.panopticrecon_variant)
        self.pr_pseudo = PanopticReconTally(LabelMap.from_classes(scene.classes), ecfg.panopticrecon_variant)
        self.thing_ids = torch.as_tensor(scene.classes.thing_ids)
        # The pseudo masks as read from disk, before any training-side check such as
        # mask_repair.depth_tol; their ids are per frame, so offset by frame (stride: the
        # largest id of the scored frames + 1, as fusion.per_frame_unique_ids does).
        as_read = scene.pseudo_semantic_as_read is not None
        self.raw_sem = scene.pseudo_semantic_as_read if as_read else scene.pseudo_semantic
        self.raw_ins = scene.pseudo_instance_as_read if as_read else scene.pseudo_instance
        self.stride = 1 + max((int(self.raw_ins[i].max()) for i in ecfg.frame_ids(scene)), default=0) \
            if panoptic else 0
        self.segments: list[np.ndarray] = []  # per frame: its predicted (class, instance) pairs

    def add(self, k: int, i: int, maps: dict) -> dict[str, torch.Tensor]:
        """Frame i, the k-th scored -> its label maps [H, W] by name (pred/gt/pseudo)."""
        self.psnr.append(float(psnr(maps["rgb"], self.scene.images[i])))
        self.ssim.append(float(ssim(maps["rgb"].clamp(0, 1), self.scene.images[i])))
        if not self.panoptic:
            return {}
        gt_sem, gt_inst = (x[0] for x in self.scene.load_ground_truth([i], self.ecfg.image_size))
        pred_sem, pred_inst = maps["panoptic_semantic"], maps["panoptic_instance"]
        raw_ins = self.raw_ins[i]
        ps_sem, ps_inst = panoptic_fusion(self.raw_sem[i], torch.where(raw_ins > 0, raw_ins + k * self.stride,
                                                                       raw_ins), self.thing_ids)
        self.ours.add(pred_sem, pred_inst, gt_sem, gt_inst)
        self.pseudo.add(ps_sem, ps_inst, gt_sem, gt_inst)
        self.pr_ours.add(pred_sem, pred_inst, gt_sem, gt_inst)
        self.pr_pseudo.add(ps_sem, ps_inst, gt_sem, gt_inst)
        stride = int(pred_inst.max()) + 1
        keys = np.unique(pred_sem.reshape(-1).numpy() * stride + pred_inst.reshape(-1).numpy())
        self.segments.append(np.stack([keys // stride, keys % stride], 1))
        return {"pred_semantic": pred_sem, "pred_instance": pred_inst, "gt_semantic": gt_sem,
                "gt_instance": gt_inst, "pseudo_semantic": ps_sem, "pseudo_instance": ps_inst}

    def dropped(self) -> np.ndarray:
        """[K, 2] (class, instance) of the thing segments the small-segment rule sets to void
        (`eval.min_segment_frac` of all scored pixels, as fusion.drop_small_segments)."""
        if not self.panoptic or self.ecfg.min_segment_frac <= 0:
            return np.zeros((0, 2), np.int64)
        min_px = int(self.ecfg.min_segment_frac * self.ours.num_pixels)
        return self.ours.small_things(self.scene.classes.thing_ids, min_px)

    def frames_holding(self, segments: np.ndarray) -> list[int]:
        """Positions k of the scored frames that show any of these segments [K, 2]."""
        return [k for k, seg in enumerate(self.segments) if is_segment(seg[:, 0], seg[:, 1], segments).any()]

    def result(self) -> dict[str, float]:
        n = len(self.psnr)
        out = {"test/psnr": sum(self.psnr) / n, "test/ssim": sum(self.ssim) / n}
        if self.panoptic:
            ours = self.ours.with_void_segments(self.dropped()).evaluate(
                self.scene.classes, robust_threshold=self.ecfg.robust_threshold)
            pseudo = self.pseudo.evaluate(self.scene.classes, robust_threshold=self.ecfg.robust_threshold)
            out.update({f"test/{k}": float(ours[k]) for k in METRIC_KEYS if k in ours})
            out.update({f"pseudo/{k}": float(pseudo[k]) for k in METRIC_KEYS if k in pseudo})
            out.update(self.pr_ours.with_void_segments(self.dropped()).metrics("test"))
            out.update(self.pr_pseudo.metrics("pseudo"))
        return out


def void_segments(sem: torch.Tensor, inst: torch.Tensor, segments: np.ndarray
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Fused maps with the given (class, instance) segments [K, 2] set to void (0, 0)."""
    hit = torch.from_numpy(is_segment(sem.numpy(), inst.numpy(), segments))
    zero = torch.zeros_like(sem)
    return torch.where(hit, zero, sem), torch.where(hit, zero, inst)


def score(frames: list[dict], scene, ecfg: EvalConfig, panoptic: bool = True
          ) -> tuple[dict[str, float], dict[str, torch.Tensor]]:
    """Figures of rendered frames held in a list (render_frames) -> (metrics, label maps
    [F, H, W] by name: pred_/gt_/pseudo_ semantic and instance, small segments voided)."""
    scorer = FrameScorer(scene, ecfg, panoptic)
    labels = [scorer.add(k, i, maps) for k, (i, maps) in enumerate(zip(ecfg.frame_ids(scene), frames))]
    metrics = scorer.result()
    if not panoptic:
        return metrics, {}
    dropped = scorer.dropped()
    for frame in labels:
        frame["pred_semantic"], frame["pred_instance"] = void_segments(
            frame["pred_semantic"], frame["pred_instance"], dropped)
    return metrics, {key: torch.stack([f[key] for f in labels]) for key in labels[0]}


# ---------------------------------------------------------------------- export
@torch.no_grad()
def export_ply(module, path: Path) -> None:
    """Standard 3DGS PLY with every SH band, plus every head's per-Gaussian labels (semantic_class,
    instance_query) and, for a panoptic run, `class_id` / `instance_id`: each Gaussian's class and
    object id (0 = stuff) as objects.json, the viewer and `psplat export` number them (with the
    run folder's object_groups.pt beside `path`, as `psplat.predict.objects.gaussian_labels`)."""
    geom = module.base.activate(module.params)
    extra = {}
    for head in module.heads.values():
        extra.update(head.gaussian_labels(module.params, geom))
    if is_panoptic(module):
        file = Path(path).parent / QueryGroups.FILE
        groups = (QueryGroups.load(file, module.store.num_gaussians, module.heads["instance"].num_queries)
                  if file.exists() else None)
        things = module.heads["instance"].thing_ids
        with grouped_instance_head(module, groups):
            column = module.heads["instance"].gaussian_instance_labels(geom.means, module.params["ins_feat"]).argmax(-1)
        column = column if groups is None else groups.merged_to.to(column.device)[column]
        semantic = extra["semantic_class"].long()
        extra["class_id"] = semantic
        extra["instance_id"] = torch.where(torch.isin(semantic, things.to(semantic.device)), column + 1, 0)
    write_gaussian_ply(path, geom.means, geom.scales, geom.quats, geom.opacities, geom.colors, extra=extra,
                       sh_rest=geom.sh_rest)


def panoptic_panel(maps: dict, scene, labels: dict, frame_id: int) -> np.ndarray:
    """Row: render | RGB | semantic: ours, pseudo, GT | instance: ours, pseudo, GT.
    maps: the frame's renders; labels: its [H, W] label maps by name (FrameScorer.add)."""
    n_cls = scene.classes.num_classes
    tiles = [to_uint8(maps["rgb"]), to_uint8(scene.images[frame_id])]
    tiles += [colorize_labels(labels[f"{w}_semantic"], n_cls) for w in ("pred", "pseudo", "gt")]
    tiles += [colorize_labels(labels[f"{w}_instance"]) for w in ("pred", "pseudo", "gt")]
    return captioned_panel(tiles, PANOPTIC_PANEL_CAPTIONS, scene.classes.names)


def evaluate_run(module, scene, run_dir: Path, ecfg: EvalConfig | None = None, groups=None
                 ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """The whole pipeline, frame by frame; returns (metrics, final panels by logger key).

    Writes renders/<frame>.png, predictions/ (the export layout), point_cloud.ply and
    panels/<frame>.png under run_dir.  The grouping of queries into objects it scores with
    (`groups`, else `object_groups`) is written to <run_dir>/object_groups.pt, so that the
    viewer, `psplat.tools.edit` and `psplat.tools.export_objects` list the objects the scores
    count."""
    ecfg = ecfg or EvalConfig()
    run_dir = Path(run_dir)
    if groups is None:
        groups = object_groups(module, scene, ecfg)
    if groups is None:  # grouping off now: the objects are the queries again
        (run_dir / QueryGroups.FILE).unlink(missing_ok=True)
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        groups.save(run_dir / QueryGroups.FILE, module.store.num_gaussians,
                    module.heads["instance"].num_queries)
    panoptic = is_panoptic(module)
    scorer = FrameScorer(scene, ecfg, panoptic)
    export = ExportWriter(run_dir / "predictions", scene.classes) if panoptic else None
    kept = []  # (maps, labels, frame index) of the panel frames
    with contextlib.closing(iter_frames(module, scene, ecfg, groups)) as frames:
        for k, (i, maps) in enumerate(frames):
            name = scene.frame_names[i]
            save_png(run_dir / "renders" / f"{name}.png", view_panel(maps, scene_view(scene, i), scene.classes.names))
            labels = scorer.add(k, i, maps)
            if panoptic:
                export.write(name, labels["pred_semantic"], labels["pred_instance"], labels["gt_semantic"],
                             labels["gt_instance"])
                if k < ecfg.panel_frames:
                    kept.append((maps, labels, i))
    metrics = scorer.result()
    export_ply(module, run_dir / "point_cloud.ply")
    panels = {}
    if panoptic:
        dropped = scorer.dropped()
        ids = ecfg.frame_ids(scene)
        for k in scorer.frames_holding(dropped):  # the rule is scene level: rewrite those frames
            name = scene.frame_names[ids[k]]
            pred_sem, pred_inst, gt_sem, gt_inst = (torch.from_numpy(m) for m in read_export_frame(export.out, name))
            export.write(name, *void_segments(pred_sem, pred_inst, dropped), gt_sem, gt_inst)
        export.close()
        for maps, labels, i in kept:
            labels["pred_semantic"], labels["pred_instance"] = void_segments(
                labels["pred_semantic"], labels["pred_instance"], dropped)
            name = scene.frame_names[i]
            panels[f"test/panel_{name}"] = panoptic_panel(maps, scene, labels, i)
            save_png(run_dir / "panels" / f"{name}.png", panels[f"test/panel_{name}"])
    return metrics, panels
