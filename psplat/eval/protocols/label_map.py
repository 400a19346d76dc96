"""The PanopticRecon++ label map: one CSV per scene, `idx,nyu40,class,label,thing,evaluated`.

Each row maps a ground-truth class id (`idx`) to an evaluation label (`label`); ground-truth ids with
no row become void (0).  Predictions are read as already being in `label` space.  `thing` is 1 for a
thing label and 0 for a stuff label; the labels of the rows with `evaluated == 1` are the classes
every PanopticRecon++ mean runs over.  When several rows give one `label` different `thing` flags,
the last row wins (the reference's reading order).  `nyu40` is informative only and may be empty;
extra columns (ScanNet++'s `raw_idx`) are ignored.

A psplat export needs no hand-written map: `LabelMap.from_classes` makes the identity map of the
scene's classes.json (every non-void class evaluated), and `write` saves it for editing or for the
reference script.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psplat.data.classes import ClassTable

COLUMNS = ("idx", "nyu40", "class", "label", "thing", "evaluated")
_REQUIRED = ("idx", "class", "label", "thing", "evaluated")


@dataclass(frozen=True)
class LabelRow:
    idx: int
    nyu40: str
    name: str
    label: int
    thing: int
    evaluated: int


@dataclass(frozen=True)
class LabelMap:
    rows: tuple[LabelRow, ...]
    source: str = "<memory>"  # where it was read from, for error messages

    def __post_init__(self):
        if not self.rows:
            raise ValueError(f"{self.source}: the label map has no rows")
        if not self.evaluated.size:
            raise ValueError(f"{self.source}: no row has evaluated == 1, so no class would be scored")
        for r in self.rows:
            if r.idx < 0 or r.label < 0:
                raise ValueError(f"{self.source}: negative id in row {r}")
            if r.label == 0 and r.evaluated == 1:
                raise ValueError(f"{self.source}: label 0 is void and cannot be evaluated (row {r})")

    @property
    def evaluated(self) -> np.ndarray:
        """int64 [E]: the sorted evaluated labels."""
        return np.unique(np.array([r.label for r in self.rows if r.evaluated == 1], np.int64))

    def thing_flags(self) -> dict[int, int]:
        """label -> thing flag (1 thing, 0 stuff); the last row of a label wins."""
        return {r.label: r.thing for r in self.rows}

    def names(self) -> dict[int, str]:
        return {r.label: r.name for r in self.rows}

    def gt_lookup(self) -> np.ndarray:
        """int64 [max idx + 1]: ground-truth id -> label, 0 for ids without a row (last row wins)."""
        lut = np.zeros(max(r.idx for r in self.rows) + 1, np.int64)
        for r in self.rows:
            lut[r.idx] = r.label
        return lut

    def nyu40_lookup(self) -> np.ndarray:
        """int64 [max nyu40 + 1]: NYU40 id -> label (the 3D ground truth's labels are NYU40 ids), 0 for
        ids without a row; rows with an empty nyu40 are skipped."""
        pairs = [(int(r.nyu40), r.label) for r in self.rows if r.nyu40.strip()]
        if not pairs:
            raise ValueError(f"{self.source}: no row has a nyu40 id, so NYU40-labelled 3D ground truth cannot "
                             "be mapped (fill the nyu40 column)")
        lut = np.zeros(max(i for i, _ in pairs) + 1, np.int64)
        for i, label in pairs:
            lut[i] = label
        return lut

    def remap_gt(self, gt_sem: np.ndarray) -> np.ndarray:
        """Ground-truth class ids (any shape) -> labels; ids beyond the table are void."""
        lut = self.gt_lookup()
        return np.where(gt_sem < lut.size, lut[np.minimum(gt_sem, lut.size - 1)], 0)

    # ------------------------------------------------------------------ construction / files
    @staticmethod
    def from_classes(classes: ClassTable) -> "LabelMap":
        """The identity map of a psplat class table: every non-void class scored, its thing flag kept."""
        rows = tuple(LabelRow(c.id, "", c.name, c.id, int(c.thing), 1) for c in classes.classes if c.id != 0)
        return LabelMap(rows, source="classes.json (default label map)")

    @staticmethod
    def read(path: str | Path) -> "LabelMap":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"label map not found: {path} (CSV with columns {','.join(COLUMNS)})")
        with open(path, newline="") as f:
            reader = csv.DictReader(f, skipinitialspace=True)
            header = [h.strip() for h in (reader.fieldnames or [])]
            missing = [c for c in _REQUIRED if c not in header]
            if missing:
                raise ValueError(f"{path}: label map lacks column(s) {missing}; header is {header}")
            rows = []
            for line, raw in enumerate(reader, start=2):
                rec = {(k or "").strip(): (v or "").strip() for k, v in raw.items() if k is not None}
                if not any(rec.values()):
                    continue  # a blank line
                try:
                    rows.append(LabelRow(int(rec["idx"]), rec.get("nyu40", ""), rec["class"], int(rec["label"]),
                                         int(rec["thing"]), int(rec["evaluated"])))
                except ValueError as e:
                    raise ValueError(f"{path}, line {line}: expected integers in idx/label/thing/evaluated, "
                                     f"got {rec}") from e
        return LabelMap(tuple(rows), source=str(path))

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(COLUMNS)
            for r in self.rows:
                w.writerow([r.idx, r.nyu40, r.name, r.label, r.thing, r.evaluated])
        return path
