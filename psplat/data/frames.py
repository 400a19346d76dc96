"""Compact per-frame storage of a scene: what lets a 3000-frame scan sit in memory.

A scene is held at the training size in the smallest lossless dtype (RGB uint8, depth uint16
millimetres, labels uint8 growing to uint16/int32 only when an id needs it) and converted to the
float / int64 tensors the rest of psplat computes with *per access*:

    scene.images[i]            -> [H, W, 3] float32 in [0, 1]
    scene.depths[i, ::2, ::2]  -> [H/2, W/2] float32 metres
    scene.pseudo_instance[ids] -> [len(ids), H, W] int64

so code written for float tensors (`scene.images[i]`, `.shape`, `len()`) keeps working, while
3000 x 320 x 240 frames take ~1.6 GB instead of ~5.5 GB as float32/int64 tensors.  Indexing the
whole stack (`scene.images[:]`) converts everything: do that only for small scenes.

`FrameBuffer` fills the stacks one frame at a time (preallocated, no list of frames + np.stack,
which would double the peak), so a reader never holds more than one full-size frame.
Written here: no library offers a dtype-growing, convert-on-read frame stack.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from psplat.data.scene_writer import DEPTH_SCALE

# Growth order of label stacks: the first dtype that holds the largest id wins.
_LABEL_DTYPES = (np.uint8, np.uint16, np.int32)


def _np_index(index: Any) -> Any:
    """Torch tensors and lists inside an index -> numpy, so numpy does the indexing."""
    if isinstance(index, Tensor):
        return index.cpu().numpy()
    if isinstance(index, tuple):
        return tuple(_np_index(i) for i in index)
    return index


class FrameStack:
    """A [F, ...] numpy array of compact values, read as torch tensors of `dtype` x `scale`."""

    def __init__(self, raw: np.ndarray, dtype: torch.dtype, scale: float | None = None):
        self.raw = raw
        self.dtype = dtype
        self.scale = scale

    @property
    def shape(self) -> torch.Size:
        return torch.Size(self.raw.shape)

    def __len__(self) -> int:
        return int(self.raw.shape[0])

    def __getitem__(self, index: Any) -> Tensor:
        part = np.asarray(self.raw[_np_index(index)])
        if part.dtype == np.uint16:  # torch has few uint16 kernels: widen first
            part = part.astype(np.int32)
        out = torch.from_numpy(np.ascontiguousarray(part)).to(self.dtype)
        return out.mul_(self.scale) if self.scale is not None else out

    def numpy(self) -> np.ndarray:
        """The compact array itself (no copy): for writers and converters."""
        return self.raw

    @property
    def nbytes(self) -> int:
        return int(self.raw.nbytes)

    def __repr__(self) -> str:
        return f"FrameStack({tuple(self.raw.shape)}, stored {self.raw.dtype}, read as {self.dtype})"


def _label_dtype_for(top: int) -> np.dtype:
    for dtype in _LABEL_DTYPES:
        if top <= np.iinfo(dtype).max:
            return np.dtype(dtype)
    raise ValueError(f"label id {top} does not fit in int32")


class FrameBuffer:
    """Preallocated stacks for F frames of size (W, H), filled with `put(i, ...)`.

    depth=False allocates no depth memory that is ever touched (np.zeros pages are lazy), so a
    depth-free scene reads as all-zero depth (= invalid everywhere) at no cost.
    """

    def __init__(self, num_frames: int, size: tuple[int, int], depth: bool = True):
        w, h = int(size[0]), int(size[1])
        self.size = (w, h)
        self.has_depth = depth
        self.rgb = np.empty((num_frames, h, w, 3), np.uint8)
        self.depth_mm = np.zeros((num_frames, h, w), np.uint16)
        self.labels = {key: np.zeros((num_frames, h, w), np.uint8)
                       for key in ("pseudo_semantic", "pseudo_instance")}

    def put(self, i: int, rgb: np.ndarray, depth_m: np.ndarray | None, pseudo_semantic: np.ndarray,
            pseudo_instance: np.ndarray) -> None:
        """rgb [H, W, 3] uint8, depth_m [H, W] float metres (0 = invalid) or None, labels [H, W] ints."""
        self.rgb[i] = rgb
        if depth_m is not None:  # float32 in place: this runs once per frame of a 3000-frame scan
            mm = np.asarray(depth_m, np.float32) * np.float32(DEPTH_SCALE)
            mm[~np.isfinite(mm)] = 0.0
            np.rint(mm, out=mm)
            np.clip(mm, 0, np.iinfo(np.uint16).max, out=mm)
            self.depth_mm[i] = mm
        for key, labels in (("pseudo_semantic", pseudo_semantic), ("pseudo_instance", pseudo_instance)):
            labels = np.asarray(labels)
            if labels.dtype.kind == "i" and labels.size and labels.min() < 0:
                raise ValueError(f"{key} of frame {i}: negative label id {labels.min()}")
            top = int(labels.max()) if labels.size else 0
            need = _label_dtype_for(top)
            if need.itemsize > self.labels[key].dtype.itemsize:  # grow once, lossless
                self.labels[key] = self.labels[key].astype(need)
            self.labels[key][i] = labels

    def stacks(self) -> dict[str, FrameStack]:
        """The SceneData fields images / depths / pseudo_semantic / pseudo_instance."""
        return {
            "images": FrameStack(self.rgb, torch.float32, 1.0 / 255.0),
            "depths": FrameStack(self.depth_mm, torch.float32, 1.0 / DEPTH_SCALE),
            "pseudo_semantic": FrameStack(self.labels["pseudo_semantic"], torch.int64),
            "pseudo_instance": FrameStack(self.labels["pseudo_instance"], torch.int64),
        }

    @property
    def nbytes(self) -> int:
        touched = self.depth_mm.nbytes if self.has_depth else 0
        return int(self.rgb.nbytes + touched + sum(a.nbytes for a in self.labels.values()))
