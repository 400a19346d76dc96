"""Panoptic scores of a trained run and of the pseudo masks, on the held-out frames.

Ground truth is read here, after training, and nowhere in the training loop.
"""

from __future__ import annotations

from pathlib import Path

import torch

from psplat.heads.panoptic import panoptic_fusion

METRIC_KEYS = ("pq", "sq", "rq", "pq_things", "sq_things", "rq_things", "pq_stuff", "sq_stuff",
               "rq_stuff", "miou", "macc", "mcov", "mwcov")


def fused_predictions(frames: list[dict]) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-frame fused maps -> (semantic [F,H,W], instance [F,H,W])."""
    return (torch.stack([f["panoptic_semantic"] for f in frames]),
            torch.stack([f["panoptic_instance"] for f in frames]))


def per_frame_unique_ids(instance: torch.Tensor) -> torch.Tensor:
    """[F, H, W] per-frame instance ids -> ids unique across frames (0 stays 0).

    Pseudo-mask ids mean nothing across frames; scored at scene level without this, id 3 of
    frame A and id 3 of frame B would wrongly count as one segment.
    """
    stride = int(instance.max()) + 1
    offsets = torch.arange(instance.shape[0], device=instance.device).view(-1, 1, 1) * stride
    return torch.where(instance > 0, instance + offsets, instance)


def evaluate_panoptic_run(frames: list[dict], scene, root, run_dir: Path, cfg
                          ) -> tuple[dict[str, float], dict[str, torch.Tensor]]:
    """Scores renders and pseudo masks; returns (metrics, label maps [F,H,W] for pictures)."""
    from psplat.data import load_ground_truth
    from psplat.eval import evaluate_panoptic, write_export

    names = [scene.frame_names[i] for i in scene.test_ids]
    image_size = tuple(cfg.data.image_size) if cfg.data.get("image_size") else None
    gt_sem, gt_inst = load_ground_truth(root, names, image_size=image_size)
    thing_ids = torch.as_tensor(scene.classes.thing_ids)
    pred_sem, pred_inst = fused_predictions(frames)
    robust = cfg.get("eval", {}).get("robust_threshold", 0.005)
    ours = evaluate_panoptic(pred_sem, pred_inst, gt_sem, gt_inst, scene.classes, robust_threshold=robust)
    # The pseudo masks of the same frames, scored the same way (their ids are per frame).
    ps_sem, ps_inst = panoptic_fusion(scene.pseudo_semantic[scene.test_ids],
                                      per_frame_unique_ids(scene.pseudo_instance[scene.test_ids]),
                                      thing_ids)
    pseudo = evaluate_panoptic(ps_sem, ps_inst, gt_sem, gt_inst, scene.classes, robust_threshold=robust)
    write_export(run_dir / "predictions", names, pred_sem, pred_inst, gt_sem, gt_inst, scene.classes)
    out = {f"test/{k}": float(ours[k]) for k in METRIC_KEYS}
    out.update({f"pseudo/{k}": float(pseudo[k]) for k in METRIC_KEYS})
    labels = {"pred_semantic": pred_sem, "pred_instance": pred_inst, "gt_semantic": gt_sem,
              "gt_instance": gt_inst, "pseudo_semantic": ps_sem, "pseudo_instance": ps_inst}
    return out, labels


def format_panoptic_rows(metrics: dict[str, float]) -> str:
    from psplat.eval.table import format_metric_table

    rows = {"renders": {k: metrics.get(f"test/{k}") for k in METRIC_KEYS},
            "pseudo masks": {k: metrics.get(f"pseudo/{k}") for k in METRIC_KEYS}}
    return format_metric_table(rows)
