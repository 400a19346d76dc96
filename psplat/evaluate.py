"""After training: render the held-out frames, score them, write renders, PLY and predictions.

This is the only place besides `psplat.eval` that reads ground-truth labels, and it runs
after `trainer.fit` has returned.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from psplat.datamodule import scene_view
from psplat.losses.photometric import psnr, ssim
from psplat.ply import write_gaussian_ply
from psplat.viz import colorize_labels, save_png, to_uint8, view_panel


KEEP = ("rgb", "depth", "alpha", "semantic", "instance", "panoptic_semantic", "panoptic_instance")


@torch.no_grad()
def render_test_frames(module, scene, fusion: str = "query_class") -> list[dict]:
    """Render every held-out frame, fuse panoptic labels; returns small per-frame maps on the CPU."""
    from psplat.heads.panoptic import panoptic_fusion, query_class_fusion, query_classes

    module.eval()
    device = module.device
    thing_ids = torch.as_tensor(scene.classes.thing_ids, device=device)
    panoptic = "semantic" in module.heads and "instance" in module.heads
    if panoptic and fusion == "query_class":
        geom = module.base.activate(module.params)
        q_class = query_classes(module.heads["semantic"], module.heads["instance"], module.params, geom, thing_ids)
    frames = []
    for i in scene.test_ids:
        view = {k: (v.to(device) if torch.is_tensor(v) else v) for k, v in scene_view(scene, i).items()}
        maps = module.render(view)
        if panoptic and fusion == "query_class":
            sem, ins = query_class_fusion(maps["semantic"], maps["instance_probs"], q_class, thing_ids)
        elif panoptic:
            sem, ins = panoptic_fusion(maps["semantic"], maps["instance"], thing_ids)
        if panoptic:
            maps["panoptic_semantic"], maps["panoptic_instance"] = sem, ins
        frames.append({k: maps[k].cpu() for k in KEEP if k in maps})
    return frames


def photometric_metrics(frames: list[dict], scene) -> dict[str, float]:
    ps, ss = [], []
    for maps, i in zip(frames, scene.test_ids):
        gt = scene.images[i]
        ps.append(float(psnr(maps["rgb"], gt)))
        ss.append(float(ssim(maps["rgb"].clamp(0, 1), gt)))
    return {"test/psnr": sum(ps) / len(ps), "test/ssim": sum(ss) / len(ss)}


def write_renders(frames: list[dict], scene, out_dir: Path) -> None:
    for maps, i in zip(frames, scene.test_ids):
        view = scene_view(scene, i)
        save_png(out_dir / f"{scene.frame_names[i]}.png", view_panel(maps, view))


@torch.no_grad()
def export_ply(module, path: Path) -> None:
    geom = module.base.activate(module.params)
    extra = {}
    for head in module.heads.values():
        extra.update(head.gaussian_labels(module.params, geom))
    write_gaussian_ply(path, geom.means, geom.scales, geom.quats, geom.opacities, geom.colors,
                       extra=extra)


def panoptic_panel(frames: list[dict], scene, labels: dict, k: int) -> np.ndarray:
    """Row: render | RGB | semantic: ours, pseudo, GT | instance: ours, pseudo, GT."""
    i = scene.test_ids[k]
    n_cls = scene.classes.num_classes
    tiles = [to_uint8(frames[k]["rgb"]), to_uint8(scene.images[i])]
    tiles += [colorize_labels(labels[f"{w}_semantic"][k], n_cls) for w in ("pred", "pseudo", "gt")]
    tiles += [colorize_labels(labels[f"{w}_instance"][k]) for w in ("pred", "pseudo", "gt")]
    return np.concatenate(tiles, axis=1)


def evaluate_run(module, scene, root, run_dir: Path, cfg, panel_frames: int = 2
                 ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """Returns (metrics, final panels by name) and writes renders, PLY and predictions."""
    fusion = cfg.head.get("fusion", "query_class") if cfg.get("head") else "pixel"
    frames = render_test_frames(module, scene, fusion)
    metrics = photometric_metrics(frames, scene)
    write_renders(frames, scene, run_dir / "renders")
    export_ply(module, run_dir / "point_cloud.ply")
    panels = {}
    if len(module.heads):
        from psplat.evaluate_panoptic import evaluate_panoptic_run

        pan, labels = evaluate_panoptic_run(frames, scene, root, run_dir, cfg)
        metrics.update(pan)
        for k in range(min(panel_frames, len(frames))):
            name = scene.frame_names[scene.test_ids[k]]
            panels[f"test/panel_{name}"] = panoptic_panel(frames, scene, labels, k)
            save_png(run_dir / "panels" / f"{name}.png", panels[f"test/panel_{name}"])
    return metrics, panels


def format_summary(metrics: dict[str, float]) -> str:
    rows = [("held-out PSNR (dB)", "test/psnr", "{:.2f}"), ("held-out SSIM", "test/ssim", "{:.4f}"),
            ("training wall time (s)", "train/wall_s", "{:.1f}"), ("steps", "train/steps", "{:.0f}"),
            ("Gaussians", "gaussians/count", "{:.0f}")]
    lines = ["", "| metric | value |", "|---|---|"]
    lines += [f"| {name} | {fmt.format(metrics[k])} |" for name, k, fmt in rows if k in metrics]
    if "test/pq" in metrics:
        from psplat.evaluate_panoptic import format_panoptic_rows

        lines += ["", format_panoptic_rows(metrics)]
    return "\n".join(lines)
