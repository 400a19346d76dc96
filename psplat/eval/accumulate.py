"""Scene metrics added frame by frame: memory that does not grow with the number of frames.

Every scene metric (PQ^scene, mIoU/mAcc, mCov/mWCov, both class filters) is a function of how
many pixels carry each combination (pred class, pred instance, GT class, GT instance): the
segment areas, the confusion matrix and the segment intersections are all sums over it.  A
frame adds its combinations (a few hundred distinct rows for a 640x480 frame) to the table, and
`evaluate` scores the table with the same functions, weighted by the counts, so the numbers are
exactly those of `evaluate_panoptic` on the stacked frames (tests/eval/test_accumulate.py).

    counts = SceneCounts()
    for frame in frames:
        counts.add(pred_sem, pred_inst, gt_sem, gt_inst)      # [H, W] each
    counts = counts.without_small_things(thing_ids, min_px)    # eval.min_segment_frac, optional
    metrics = counts.evaluate(classes, robust_threshold)

GT-void pixels are kept in the table (the scene-level small-segment rule counts predicted
segments over every pixel) and dropped when scoring, as the metrics do.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from ..data.classes import ClassTable
from ._counting import _as_labels, tabulate
from .metrics import evaluate_panoptic

#: pending rows tabulated together once they exceed this (bounds the table's memory)
_MERGE_ROWS = 1 << 20


class SceneCounts:
    """Pixel counts of (pred class, pred instance, GT class, GT instance), added frame by frame."""

    COLUMNS = ("pred_sem", "pred_inst", "gt_sem", "gt_inst")

    def __init__(self):
        self._pending: list[tuple[list[np.ndarray], np.ndarray]] = []
        self._pending_rows = 0
        self.num_pixels = 0
        """Pixels added, GT void included (the denominator of eval.min_segment_frac)."""

    def add(self, pred_sem, pred_inst, gt_sem, gt_inst) -> None:
        """One frame (or any batch of pixels): four label maps of one shape (arrays or tensors)."""
        maps = {k: _as_labels(v, k) for k, v in zip(self.COLUMNS, (pred_sem, pred_inst, gt_sem, gt_inst))}
        shapes = {k: v.shape for k, v in maps.items()}
        if len(set(shapes.values())) != 1:
            raise ValueError(f"label maps must have identical shapes, got {shapes}")
        cols = [v.reshape(-1).astype(np.int64, copy=False) for v in maps.values()]
        self.num_pixels += int(cols[0].size)
        self._push(*tabulate(cols))

    def _push(self, cols: list[np.ndarray], weights: np.ndarray) -> None:
        self._pending.append((cols, weights))
        self._pending_rows += int(weights.size)
        if self._pending_rows > _MERGE_ROWS and len(self._pending) > 1:
            self._pending = [self._merged()]
            self._pending_rows = int(self._pending[0][1].size)

    def _merged(self) -> tuple[list[np.ndarray], np.ndarray]:
        if not self._pending:
            return [np.zeros(0, np.int64) for _ in self.COLUMNS], np.zeros(0, np.int64)
        cols = [np.concatenate([p[0][c] for p in self._pending]) for c in range(len(self.COLUMNS))]
        return tabulate(cols, np.concatenate([p[1] for p in self._pending]))

    def table(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """({column: [M]} distinct combinations in lexicographic order, int64 pixel counts [M])."""
        self._pending = [self._merged()]
        self._pending_rows = int(self._pending[0][1].size)
        cols, weights = self._pending[0]
        return dict(zip(self.COLUMNS, cols)), weights

    def small_things(self, thing_ids: Iterable[int], min_px: int) -> np.ndarray:
        """-> [K, 2] (class, instance) of the predicted thing segments (instance > 0) with fewer
        than min_px pixels over all the pixels added (`psplat.predict.fusion.drop_small_segments`)."""
        rows, w = self.table()
        things = np.asarray(sorted({int(c) for c in thing_ids}), np.int64)
        thing = np.isin(rows["pred_sem"], things) & (rows["pred_inst"] > 0)
        if min_px <= 0 or not thing.any():
            return np.zeros((0, 2), np.int64)
        (sem, inst), area = tabulate([rows["pred_sem"][thing], rows["pred_inst"][thing]], w[thing])
        small = area < min_px
        return np.stack([sem[small], inst[small]], 1)

    def with_void_segments(self, segments: np.ndarray) -> "SceneCounts":
        """A copy with the predicted segments [K, 2] (class, instance) set to void (0, 0)."""
        rows, w = self.table()
        out = SceneCounts()
        out.num_pixels = self.num_pixels
        cols = [rows[k].copy() for k in self.COLUMNS]
        if len(segments):
            hit = is_segment(cols[0], cols[1], segments)
            cols[0][hit] = 0
            cols[1][hit] = 0
        out._push(*tabulate(cols, w))
        return out

    def without_small_things(self, thing_ids: Iterable[int], min_px: int) -> "SceneCounts":
        """with_void_segments(small_things(...)): the scene-level minimum-area rule."""
        return self.with_void_segments(self.small_things(thing_ids, min_px))

    def evaluate(self, classes: ClassTable, robust_threshold: float = 0.005) -> dict[str, float]:
        """The metrics of `evaluate_panoptic` over every pixel added."""
        rows, w = self.table()
        if not w.size:
            raise ValueError("SceneCounts.evaluate: no pixels were added")
        return evaluate_panoptic(rows["pred_sem"], rows["pred_inst"], rows["gt_sem"], rows["gt_inst"],
                                 classes, robust_threshold, weights=w)


def is_segment(sem: np.ndarray, inst: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Mask of the entries whose (sem, inst) is one of segments [K, 2]. sem, inst: same shape."""
    segments = np.asarray(segments, np.int64).reshape(-1, 2)
    if not len(segments):
        return np.zeros(np.shape(sem), bool)
    stride = int(max(np.max(inst, initial=0), segments[:, 1].max())) + 1
    return np.isin(np.asarray(sem, np.int64) * stride + inst, segments[:, 0] * stride + segments[:, 1])


__all__ = ["SceneCounts", "is_segment"]
