"""After training: render the held-out views -> fuse -> score -> export.

The only place besides `psplat.eval.cli` that reads ground-truth labels; it runs after
`trainer.fit` has returned, and takes an `EvalConfig`, never the Hydra tree.

    frames = render_frames(module, scene, ecfg)           # maps per frame, fused, on the CPU
    metrics, labels = score(frames, scene, ecfg)     # photometric + panoptic of renders and pseudo masks
    panels = export(module, frames, labels, scene, run_dir, ecfg)   # renders/, panels/, PLY, predictions/
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from psplat.core.ply import write_gaussian_ply
from psplat.core.viz import PANOPTIC_PANEL_CAPTIONS, captioned_panel, colorize_labels, save_png, to_uint8, view_panel
from psplat.data.views import device_view, scene_view
from psplat.eval.config import EvalConfig
from psplat.eval.export import write_export
from psplat.eval.metrics import METRIC_KEYS, evaluate_panoptic
from psplat.heads.query_init import anchor_frames
from psplat.losses.photometric import psnr, ssim
from psplat.predict.fusion import (
    drop_small_segments,
    merge_split_queries,
    mixed_queries,
    panoptic_fusion,
    per_frame_unique_ids,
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
    """Render every scored frame and fuse panoptic labels; returns small per-frame maps on the CPU.

    With `eval.gaussian_grouping` (or a grouping given as `groups`, e.g. the one an edited run
    inherited), queries owning two objects render as two for the duration of this call and
    pieces of one object are joined (`psplat.predict.grouping`); that grouping replaces
    `eval.merge_split_queries`.  The module is left as it was.
    """
    module.eval()
    if groups is None:
        groups = object_groups(module, scene, ecfg)
    if groups is None:
        return _render_frames(module, scene, ecfg)
    import dataclasses

    ecfg = dataclasses.replace(ecfg, merge_split_queries=None)
    with grouped_instance_head(module, groups):
        return _render_frames(module, scene, ecfg, groups.merged_to)


def _render_frames(module, scene, ecfg: EvalConfig, merged_to=None) -> list[dict]:
    """render_frames' loop; merged_to [Q] (a grouping found before) is used as the merge rule's."""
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
    frames = []
    for i in ecfg.frame_ids(scene):
        view = device_view(scene, i, device)
        maps = module.render(view)
        if panoptic and ecfg.fusion == "query_class":
            sem, ins = query_class_fusion(maps["semantic"], maps["instance_probs"], q_class, thing_ids, mixed)
        elif panoptic:
            sem, ins = panoptic_fusion(maps["semantic"], maps["instance"], thing_ids)
        if panoptic:
            if merged_to is not None:
                ins = columns_to_objects(ins, merged_to)
            maps["panoptic_semantic"], maps["panoptic_instance"] = sem, ins
        frames.append({k: maps[k].cpu() for k in KEEP if k in maps})
    return frames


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
    q_maps, sems = [], []
    for i in ids:
        view = device_view(scene, i, device)
        maps = module.render(view)
        q_maps.append(maps["instance_probs"].argmax(-1).cpu())
        sems.append(maps["semantic"].cpu())
    n_q = module.heads["instance"].num_queries
    hist = query_class_histogram(q_maps, sems, thing_ids.cpu(), n_q, int(scene.classes.num_classes) + 1)
    if q_class is None:  # pixel fusion: a query's class = the semantic class of most of its pixels
        q_class = hist.argmax(-1)
    mixed = None if ecfg.mixed_query_share is None else mixed_queries(hist, float(ecfg.mixed_query_share))
    merged_to = None
    if ecfg.merge_split_queries is not None:
        together, apart = pseudo_mask_co_ownership(q_maps, [scene.pseudo_semantic[i] for i in ids],
                                                   [scene.pseudo_instance[i] for i in ids], thing_ids, n_q)
        # A mixed query is more than one object: it joins no group (its class is per pixel).
        cls = q_class.cpu().clone()
        if mixed is not None:
            cls[mixed] = -1 - torch.arange(int(mixed.sum()))
        merged_to = merge_split_queries(together, apart, cls, float(ecfg.merge_split_queries))
    return merged_to, mixed


# ---------------------------------------------------------------------- score
def photometric_metrics(frames: list[dict], scene, frame_ids: list[int]) -> dict[str, float]:
    ps = [float(psnr(m["rgb"], scene.images[i])) for m, i in zip(frames, frame_ids)]
    ss = [float(ssim(m["rgb"].clamp(0, 1), scene.images[i])) for m, i in zip(frames, frame_ids)]
    return {"test/psnr": sum(ps) / len(ps), "test/ssim": sum(ss) / len(ss)}


def panoptic_metrics(frames: list[dict], scene, ecfg: EvalConfig
                     ) -> tuple[dict[str, float], dict[str, torch.Tensor]]:
    """Scores the fused renders and the pseudo masks of the same frames against the ground truth.

    Returns ({test/<key>, pseudo/<key>}, label maps [F, H, W] by name for pictures and export).
    """
    ids = ecfg.frame_ids(scene)
    gt_sem, gt_inst = scene.load_ground_truth(ids, ecfg.image_size)
    pred_sem = torch.stack([f["panoptic_semantic"] for f in frames])
    pred_inst = torch.stack([f["panoptic_instance"] for f in frames])
    if ecfg.min_segment_frac > 0:  # stray queries' specks -> void (scene level, so after all frames)
        pred_sem, pred_inst = drop_small_segments(pred_sem, pred_inst, torch.as_tensor(scene.classes.thing_ids),
                                                  int(ecfg.min_segment_frac * pred_sem.numel()))
    ours = evaluate_panoptic(pred_sem, pred_inst, gt_sem, gt_inst, scene.classes,
                             robust_threshold=ecfg.robust_threshold)
    # The pseudo masks, scored the same way; their ids are per frame, so made unique first.
    # (as read from disk, before any training-side check such as data.mask_depth_tol)
    as_read = scene.pseudo_semantic_as_read is not None
    raw_sem = scene.pseudo_semantic_as_read if as_read else scene.pseudo_semantic
    raw_ins = scene.pseudo_instance_as_read if as_read else scene.pseudo_instance
    ps_sem, ps_inst = panoptic_fusion(raw_sem[ids], per_frame_unique_ids(raw_ins[ids]),
                                      torch.as_tensor(scene.classes.thing_ids))
    pseudo = evaluate_panoptic(ps_sem, ps_inst, gt_sem, gt_inst, scene.classes,
                               robust_threshold=ecfg.robust_threshold)
    out = {f"test/{k}": float(ours[k]) for k in METRIC_KEYS if k in ours}
    out.update({f"pseudo/{k}": float(pseudo[k]) for k in METRIC_KEYS if k in pseudo})
    labels = {"pred_semantic": pred_sem, "pred_instance": pred_inst, "gt_semantic": gt_sem,
              "gt_instance": gt_inst, "pseudo_semantic": ps_sem, "pseudo_instance": ps_inst}
    return out, labels


def score(frames: list[dict], scene, ecfg: EvalConfig, panoptic: bool = True
          ) -> tuple[dict[str, float], dict[str, torch.Tensor]]:
    metrics = photometric_metrics(frames, scene, ecfg.frame_ids(scene))
    labels: dict[str, torch.Tensor] = {}
    if panoptic:
        pan, labels = panoptic_metrics(frames, scene, ecfg)
        metrics.update(pan)
    return metrics, labels


# ---------------------------------------------------------------------- export
@torch.no_grad()
def export_ply(module, path: Path) -> None:
    """Standard 3DGS PLY plus every head's per-Gaussian labels (semantic_class, instance_query)."""
    geom = module.base.activate(module.params)
    extra = {}
    for head in module.heads.values():
        extra.update(head.gaussian_labels(module.params, geom))
    write_gaussian_ply(path, geom.means, geom.scales, geom.quats, geom.opacities, geom.colors, extra=extra)


def panoptic_panel(frames: list[dict], scene, labels: dict, k: int, frame_id: int) -> np.ndarray:
    """Row: render | RGB | semantic: ours, pseudo, GT | instance: ours, pseudo, GT."""
    n_cls = scene.classes.num_classes
    tiles = [to_uint8(frames[k]["rgb"]), to_uint8(scene.images[frame_id])]
    tiles += [colorize_labels(labels[f"{w}_semantic"][k], n_cls) for w in ("pred", "pseudo", "gt")]
    tiles += [colorize_labels(labels[f"{w}_instance"][k]) for w in ("pred", "pseudo", "gt")]
    return captioned_panel(tiles, PANOPTIC_PANEL_CAPTIONS, scene.classes.names)


def export(module, frames: list[dict], labels: dict, scene, run_dir: Path, ecfg: EvalConfig
           ) -> dict[str, np.ndarray]:
    """Writes renders/, point_cloud.ply, predictions/ and panels/; returns the panels by logger key."""
    ids = ecfg.frame_ids(scene)
    names = [scene.frame_names[i] for i in ids]
    for maps, i, name in zip(frames, ids, names):
        save_png(run_dir / "renders" / f"{name}.png", view_panel(maps, scene_view(scene, i), scene.classes.names))
    export_ply(module, run_dir / "point_cloud.ply")
    panels = {}
    if labels:
        write_export(run_dir / "predictions", names, labels["pred_semantic"], labels["pred_instance"],
                     labels["gt_semantic"], labels["gt_instance"], scene.classes)
        for k in range(min(ecfg.panel_frames, len(frames))):
            panels[f"test/panel_{names[k]}"] = panoptic_panel(frames, scene, labels, k, ids[k])
            save_png(run_dir / "panels" / f"{names[k]}.png", panels[f"test/panel_{names[k]}"])
    return panels


def evaluate_run(module, scene, run_dir: Path, ecfg: EvalConfig | None = None, groups=None
                 ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """The whole pipeline; returns (metrics, final panels by logger key).

    The grouping of queries into objects it scores with (`groups`, else `object_groups`) is
    written to <run_dir>/object_groups.pt, so that the viewer, `psplat.tools.edit` and
    `psplat.tools.export_objects` list the objects the scores count."""
    ecfg = ecfg or EvalConfig()
    if groups is None:
        groups = object_groups(module, scene, ecfg)
    frames = render_frames(module, scene, ecfg, groups)

    if groups is None:  # grouping off now: the objects are the queries again
        (Path(run_dir) / QueryGroups.FILE).unlink(missing_ok=True)
    else:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        groups.save(Path(run_dir) / QueryGroups.FILE, module.store.num_gaussians,
                    module.heads["instance"].num_queries)
    metrics, labels = score(frames, scene, ecfg, panoptic=is_panoptic(module))
    panels = export(module, frames, labels, scene, Path(run_dir), ecfg)
    return metrics, panels
