"""Per-frame export of predictions next to ground truth, so other evaluators can score them.

Layout (docs/metrics.md, "Prediction export"):
    out_dir/pred_semantics/<frame>.png   uint16 class ids
    out_dir/pred_instance/<frame>.png    uint16 instance ids (0 = no instance)
    out_dir/gt_semantics/<frame>.png     uint16 class ids (0 = void)
    out_dir/gt_instance/<frame>.png      uint16 instance ids
    out_dir/classes.json                 [{"id", "name", "thing"}, ...] (ClassTable format)
    out_dir/splits.json                  {"test": [frame names in order]}
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from ..data.classes import ClassTable
from ._counting import as_int_array

SUBDIRS = ("pred_semantics", "pred_instance", "gt_semantics", "gt_instance")
_UINT16_MAX = np.iinfo(np.uint16).max


def _check_names(frame_names: Sequence[str]) -> list[str]:
    names = [str(n) for n in frame_names]
    for n in names:
        # A separator or dot-name would write outside the four folders or collide on disk.
        if not n or n in (".", "..") or "/" in n or "\\" in n:
            raise ValueError(f"invalid frame name {n!r}: must be a plain file stem")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"duplicate frame names: {dup}")
    return names


def _frames(x, name: str, n: int) -> list[np.ndarray]:
    """[F, H, W] array/tensor or a sequence of F [H, W] maps -> list of uint16 [H, W]."""
    maps = [as_int_array(f, name) for f in (x if isinstance(x, (list, tuple)) else as_int_array(x, name))]
    if len(maps) != n:
        raise ValueError(f"{name}: {len(maps)} frames but {n} frame names")
    for i, m in enumerate(maps):
        if m.ndim != 2:
            raise ValueError(f"{name}[{i}]: expected an [H, W] map, got shape {m.shape}")
        if m.size and m.max() > _UINT16_MAX:
            raise ValueError(f"{name}[{i}]: id {int(m.max())} does not fit a uint16 PNG")
    return [m.astype(np.uint16) for m in maps]


class ExportWriter:
    """Writes the export layout frame by frame (memory: one frame), then the tables on `close`.

        with ExportWriter(out_dir, classes) as out:
            for name, maps in frames:
                out.write(name, pred_sem, pred_inst, gt_sem, gt_inst)   # [H, W] each
    """

    def __init__(self, out_dir, classes: ClassTable):
        self.out = Path(out_dir)
        self.classes = classes
        self.names: list[str] = []
        self._listed: set[str] = set()
        for sub in SUBDIRS:
            (self.out / sub).mkdir(parents=True, exist_ok=True)

    def write(self, name: str, pred_sem, pred_inst, gt_sem, gt_inst) -> None:
        """One frame's four [H, W] maps (arrays or tensors of ids < 65536); rewriting a frame
        already written replaces its files (its name is listed once)."""
        name = _check_names([name])[0]
        maps = {sub: _frames([x], sub, 1)[0] for sub, x in zip(SUBDIRS, (pred_sem, pred_inst, gt_sem, gt_inst))}
        shapes = {sub: m.shape for sub, m in maps.items()}
        if len(set(shapes.values())) != 1:
            raise ValueError(f"frame {name!r}: label maps differ in shape {shapes}")
        for sub, m in maps.items():
            path = self.out / sub / f"{name}.png"
            if not cv2.imwrite(str(path), m):
                raise OSError(f"failed to write {path}")
        if name not in self._listed:
            self.names.append(name)
            self._listed.add(name)

    def close(self) -> Path:
        """classes.json and splits.json (the frames in the order first written)."""
        self.classes.save(self.out / "classes.json")
        (self.out / "splits.json").write_text(json.dumps({"test": self.names}, indent=1))
        return self.out

    def __enter__(self) -> "ExportWriter":
        return self

    def __exit__(self, exc_type, *_) -> None:
        if exc_type is None:
            self.close()


def write_export(out_dir, frame_names: Sequence[str], pred_sem, pred_inst, gt_sem, gt_inst,
                 classes: ClassTable) -> Path:
    """Write the export layout above.  Label inputs: [F, H, W] or F-long sequences of [H, W]."""
    names = _check_names(frame_names)
    data = {sub: _frames(x, sub, len(names))
            for sub, x in zip(SUBDIRS, (pred_sem, pred_inst, gt_sem, gt_inst))}
    for i, name in enumerate(names):
        shapes = {sub: data[sub][i].shape for sub in SUBDIRS}
        if len(set(shapes.values())) != 1:
            raise ValueError(f"frame {name!r}: label maps differ in shape {shapes}")
    with ExportWriter(out_dir, classes) as out:
        for i, name in enumerate(names):
            out.write(name, *(data[sub][i] for sub in SUBDIRS))
    return out.out


def _read_map(path: Path, frame: str) -> np.ndarray:
    if not path.is_file():
        raise FileNotFoundError(f"export is missing {path} (frame {frame!r})")
    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise ValueError(f"could not decode {path} (frame {frame!r})")
    # 8-bit PNGs from other tools are fine; colour images are not label maps.
    if m.ndim != 2 or m.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{path} (frame {frame!r}): expected a single-channel 8/16-bit PNG, "
                         f"got shape {m.shape} dtype {m.dtype}")
    return m.astype(np.int32)


def read_export_frame(export_dir, name: str) -> list[np.ndarray]:
    """One frame of an export -> [pred_sem, pred_inst, gt_sem, gt_inst] int32 [H, W]."""
    d = Path(export_dir)
    return [_read_map(d / sub / f"{name}.png", name) for sub in SUBDIRS]


def read_export(export_dir):
    """Load an export -> (frame_names, pred_sem, pred_inst, gt_sem, gt_inst, classes).

    Label maps come back as int32 [F, H, W] in splits.json's "test" order.
    """
    d = Path(export_dir)
    if not d.is_dir():
        raise FileNotFoundError(f"export directory not found: {d}")
    splits = d / "splits.json"
    if not splits.is_file():
        raise FileNotFoundError(f"export is missing {splits} ({{\"test\": [frame names]}})")
    try:
        names = json.loads(splits.read_text())["test"]
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{splits}: expected {{\"test\": [frame names]}}: {e!r}") from e
    names = _check_names(names)
    if not names:
        raise ValueError(f"{splits}: no test frames listed")
    classes = ClassTable.load(d / "classes.json")

    stacks = {sub: [] for sub in SUBDIRS}
    shape = None
    for name in names:
        maps = {sub: _read_map(d / sub / f"{name}.png", name) for sub in SUBDIRS}
        shapes = {sub: m.shape for sub, m in maps.items()}
        if len(set(shapes.values())) != 1:
            raise ValueError(f"frame {name!r}: maps differ in shape {shapes}")
        if shape is None:
            shape = maps[SUBDIRS[0]].shape
        elif maps[SUBDIRS[0]].shape != shape:
            raise ValueError(f"frame {name!r} has shape {maps[SUBDIRS[0]].shape}, "
                             f"but frame {names[0]!r} has {shape}")
        for sub in ("pred_semantics", "gt_semantics"):  # ids outside the table: name file and frame
            top = int(maps[sub].max()) if maps[sub].size else 0
            if top >= classes.num_classes:
                raise ValueError(f"{d / sub / f'{name}.png'} (frame {name!r}): class id {top} is not in "
                                 f"{d / 'classes.json'} (ids 0..{classes.num_classes - 1})")
        for sub in SUBDIRS:
            stacks[sub].append(maps[sub])
    arrays = [np.stack(stacks[sub]) for sub in SUBDIRS]
    return (names, *arrays, classes)
