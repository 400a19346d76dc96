"""Label a scene's colour frames with a 2D segmenter: pseudo_semantic/, pseudo_instance/, classes.json.

Files (the layout psplat.data.scene_reader reads):
    <scene>/pseudo_semantic/<frame>.png   uint16 class ids of the vocabulary (0 = void)
    <scene>/pseudo_instance/<frame>.png   uint16 thing ids 1..n, unique within the frame only (0 = none)
    <scene>/classes.json                  written when absent, else checked against the vocabulary
    <scene>/pseudo_masks.json             how the masks were made (a resumed run must match it)
    <scene>/preview/mosaic.png            a few frames with the masks drawn over them

Resumable: a frame whose two PNGs exist is skipped unless overwrite=true; each PNG is written
to a temporary name and renamed, so an interrupted run never leaves half a file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from psplat.core.registry import target
from psplat.data.classes import ClassTable
from psplat.data.scene_reader import list_frames, read_color, read_label
from psplat.data.scene_writer import write_label
from psplat.masks.models import pick_device
from psplat.masks.preview import preview_tile, write_mosaic
from psplat.masks.vocab import Vocabulary, check_scene_classes, vocabulary_from_config

RECORD = "pseudo_masks.json"


def select_frames(all_frames: list[str], frames: Any, stride: int) -> list[str]:
    """The frames to label: `frames` (None = all, or a list of names) then every stride-th."""
    if int(stride) < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    if frames is None:
        chosen = list(all_frames)
    else:
        names = [str(f) for f in (frames if isinstance(frames, (list, tuple)) or
                                  OmegaConf.is_list(frames) else [frames])]
        known = set(all_frames)
        missing = [f for f in names if f not in known]
        if missing:
            raise ValueError(f"frames={missing[:5]}: no such colour frame(s) in the scene")
        chosen = sorted(set(names), key=int)
    return chosen[:: int(stride)]


def record_of(cfg: DictConfig, vocab: Vocabulary) -> dict:
    """What decides the masks' content (not paths, batch size or device)."""
    seg = OmegaConf.to_container(cfg.segmenter, resolve=True)
    seg.pop("_target_", None)  # which class, not what it computes (records from before it stay valid)
    for part in seg.values():
        if isinstance(part, dict):
            part.pop("path", None)
    for key in ("sam_batch",):
        seg.pop(key, None)
    return {"segmenter": seg, "vocab": vocab.name, "classes": vocab.class_table().names,
            "label_size": None if cfg.label_size is None else list(cfg.label_size)}


def _has_masks(root: Path, frame: str) -> bool:
    return any((root / d / f"{frame}.png").is_file() for d in ("pseudo_semantic", "pseudo_instance"))


def _check_record(path: Path, record: dict, overwrite: bool, frames: list[str],
                  all_frames: list[str]) -> None:
    """pseudo_masks.json describes every mask in the scene: refuse what would break that."""
    root = path.parent
    old = json.loads(path.read_text()) if path.is_file() else None
    if overwrite:
        chosen = set(frames)
        others = [f for f in all_frames if f not in chosen and _has_masks(root, f)]
        if others and old != record:
            raise ValueError(f"{path}: overwrite=true with other settings on a subset of frames would "
                             f"leave frame(s) {', '.join(others[:5])} with masks made otherwise; "
                             "select every frame (no frames=/stride=) or delete those masks")
        return
    if old is None:
        found = [f for f in frames if _has_masks(root, f)]
        if found:  # masks from elsewhere: resuming would silently keep them
            raise ValueError(f"{root}: pseudo masks of frame(s) {', '.join(found[:5])} exist but "
                             f"{path.name} does not (not made by psplat.masks); pass overwrite=true "
                             "to replace them, or label into another copy of the scene")
        return
    if old != record:
        diff = sorted(k for k in set(old) | set(record) if old.get(k) != record.get(k))
        raise ValueError(f"{path}: the masks there were made with other settings ({', '.join(diff)} "
                         "differ); pass overwrite=true to relabel every frame, or label into "
                         "another copy of the scene")


def segmenter_class(cfg: DictConfig):
    """conf/masks/segmenter/<name>.yaml names its class in `_target_` (psplat.core.registry.target);
    the class is built as cls(cfg.segmenter, vocab, device) and checks its vocabulary first."""
    return target(cfg.segmenter, "segmenter")


def build_segmenter(cfg: DictConfig, vocab: Vocabulary, device: torch.device):
    return segmenter_class(cfg)(cfg.segmenter, vocab, device)


def _write_atomic(path: Path, labels: np.ndarray) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.png")
    write_label(tmp, labels)
    os.replace(tmp, path)


def _done(root: Path, frame: str) -> bool:
    return all((root / d / f"{frame}.png").is_file() for d in ("pseudo_semantic", "pseudo_instance"))


def label_scene(cfg: DictConfig, segmenter=None) -> dict:
    """Run the configured segmenter over the scene's frames -> summary counts.

    segmenter: a ready callable (images, label_size) -> [(semantic, instance)] (tests pass one);
    None builds it from cfg.segmenter (only if some frame needs labelling).
    """
    root = Path(cfg.scene).expanduser()
    if not (root / "color").is_dir():
        raise FileNotFoundError(f"{root / 'color'}: colour folder not found; the scene must be in the "
                                "ScanNet export layout (color/<frame>.jpg|png)")
    vocab = vocabulary_from_config(cfg.vocab)
    segmenter_class(cfg).check_vocabulary(vocab)  # e.g. mask2former: the 21 ScanNet classes only
    classes_path = root / "classes.json"
    if classes_path.is_file():
        check_scene_classes(classes_path, vocab)
    all_frames = list_frames(root)
    frames = select_frames(all_frames, cfg.frames, cfg.stride)
    record = record_of(cfg, vocab)
    _check_record(root / RECORD, record, bool(cfg.overwrite), frames, all_frames)
    todo = frames if cfg.overwrite else [f for f in frames if not _done(root, f)]
    label_size = None if cfg.label_size is None else (int(cfg.label_size[0]), int(cfg.label_size[1]))

    if todo and segmenter is None:  # before any file is written: a failed load leaves none
        segmenter = build_segmenter(cfg, vocab, pick_device(str(cfg.device)))
    if not classes_path.is_file():
        vocab.class_table().save(classes_path)
    (root / RECORD).write_text(json.dumps(record, indent=1))
    for d in ("pseudo_semantic", "pseudo_instance"):
        (root / d).mkdir(exist_ok=True)
    if todo:
        _label_frames(root, todo, segmenter, int(cfg.batch_size), label_size, bool(cfg.progress),
                      vocab.class_table())
    summary = {"frames": len(frames), "labelled": len(todo), "skipped": len(frames) - len(todo)}
    if int(cfg.preview.frames) > 0 and any(_done(root, f) for f in frames):
        summary["preview"] = str(write_preview(root, frames, cfg.preview))
    return summary


def _label_frames(root: Path, frames: list[str], segmenter, batch_size: int,
                  label_size: tuple[int, int] | None, progress: bool, classes: ClassTable) -> None:
    from tqdm.auto import tqdm

    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    bar = tqdm(total=len(frames), desc=f"masks {root.name}", unit="frame", disable=not progress)
    for start in range(0, len(frames), batch_size):
        batch = frames[start:start + batch_size]
        images = [read_color(root, f) for f in batch]
        for frame, (sem, inst) in zip(batch, segmenter(images, label_size)):
            sem, inst = np.asarray(sem), np.asarray(inst)
            if sem.shape != inst.shape or sem.ndim != 2:
                raise RuntimeError(f"frame {frame}: segmenter returned maps of shapes {sem.shape} "
                                   f"and {inst.shape}")
            if sem.size and int(sem.max()) >= classes.num_classes:
                raise RuntimeError(f"frame {frame}: class id {int(sem.max())} outside the vocabulary")
            _write_atomic(root / "pseudo_instance" / f"{frame}.png", inst)
            _write_atomic(root / "pseudo_semantic" / f"{frame}.png", sem)
        bar.update(len(batch))
    bar.close()


def write_preview(root: Path, frames: list[str], cfg) -> Path:
    """Mosaic of up to cfg.frames evenly spaced frames, read back from the written files."""
    done = [f for f in frames if _done(root, f)]
    count = min(int(cfg.frames), len(done))
    picks = [done[round(i * (len(done) - 1) / max(count - 1, 1))] for i in range(count)]
    tiles = []
    for frame in dict.fromkeys(picks):
        sem = read_label(root / "pseudo_semantic" / f"{frame}.png", frame, "pseudo semantic map")
        inst = read_label(root / "pseudo_instance" / f"{frame}.png", frame, "pseudo instance map")
        tiles.append(preview_tile(frame, read_color(root, frame), sem, inst, int(cfg.max_width)))
    return write_mosaic(root / "preview" / "mosaic.png", tiles, int(cfg.columns))
