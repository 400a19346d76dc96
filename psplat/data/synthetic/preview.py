"""Inspection: panoptic / depth colour maps, a preview montage and a text summary of a scene."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from psplat.core.colors import colorize_depth, colorize_panoptic  # noqa: F401  (the one colour map)
from psplat.data.scene_reader import default_split, load_ground_truth, load_scene
from psplat.data.synthetic.config import CLASSES
from psplat.data.synthetic.generate import SyntheticScene


def write_preview(root: str | Path, out_path: str | Path, frames: list[int] | None = None,
                  scale: int = 2) -> Path:
    """Montage PNG, one row per frame: RGB | depth | GT panoptic | pseudo panoptic."""
    scene = load_scene(root)
    if frames is None:
        frames = list(np.linspace(0, scene.num_frames - 1, 4).round().astype(int))
    gt_sem, gt_inst = load_ground_truth(root, [scene.frame_names[i] for i in frames])
    rows = []
    for k, i in enumerate(frames):
        tiles = [(scene.images[i].numpy() * 255).round().astype(np.uint8),
                 colorize_depth(scene.depths[i].numpy()),
                 colorize_panoptic(gt_sem[k].numpy(), gt_inst[k].numpy()),
                 colorize_panoptic(scene.pseudo_semantic[i].numpy(), scene.pseudo_instance[i].numpy())]
        gap = np.full((scene.height, 2, 3), 255, np.uint8)
        rows.append(np.concatenate([t for tile in tiles for t in (tile, gap)][:-1], axis=1))
        rows.append(np.full((2, rows[-1].shape[1], 3), 255, np.uint8))
    montage = np.concatenate(rows[:-1], axis=0)
    montage = cv2.resize(montage, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_path), cv2.cvtColor(montage, cv2.COLOR_RGB2BGR))
    return out_path


def summarize(scene: SyntheticScene) -> str:
    """Human-readable counts: frames, split, classes, instances, GT pixel shares per class."""
    train, test = default_split(scene.frame_names)
    lines = [f"frames: {len(scene.c2w)} ({len(train)} train / {len(test)} test), "
             f"{scene.config.width}x{scene.config.height}, fx={scene.K[0, 0]:.1f}"]
    things = [o for o in scene.layout.objects if o.instance_id > 0]
    per_class = {}
    for o in things:
        per_class.setdefault(CLASSES.names[o.class_id], []).append(o.instance_id)
    stuff, thing_names = [CLASSES.names[i] for i in CLASSES.stuff_ids], [CLASSES.names[i] for i in CLASSES.thing_ids]
    lines.append(f"classes: {CLASSES.num_classes - 1} + void; stuff {stuff}; things {thing_names}")
    seen = set(np.unique(scene.gt_instance)) - {0}
    lines.append(f"instances: {len(things)} ({len(seen)} visible) "
                 + ", ".join(f"{k} x{len(v)}" for k, v in per_class.items()))
    for title, labels in (("GT", scene.gt_semantic), ("pseudo", scene.pseudo_semantic)):
        share = np.bincount(labels.ravel(), minlength=CLASSES.num_classes) / labels.size
        lines.append(f"{title} pixel share: "
                     + ", ".join(f"{n} {100 * c:.1f}%" for n, c in zip(CLASSES.names, share)))
    valid = scene.depths > 0
    lines.append(f"depth: valid {100 * valid.mean():.1f}%, range {scene.depths[valid].min():.2f}-"
                 f"{scene.depths[valid].max():.2f} m")
    return "\n".join(lines)
