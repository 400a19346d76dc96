"""What one view shows: render a camera in a mode and colour it (viewer, video, benchmark).

Modes: rgb, depth, semantic (class colours), instance (object colours), panoptic (class
colours with objects outlined, blended over RGB with an opacity).  Labels are fused as in the
evaluation (`query_class` fusion), so the viewer shows what the metrics score.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from psplat.core.viz import colorize_labels, depth_to_uint8, to_uint8
from psplat.predict.fusion import query_class_fusion
from psplat.predict.objects import object_maps, to_object_ids

MODES = ("rgb", "depth", "semantic", "instance", "panoptic")
_HEADS = {"rgb": (), "depth": (), "semantic": ("semantic", "instance"),
          "instance": ("semantic", "instance"), "panoptic": ("semantic", "instance")}


def camera_view(c2w: Tensor, K: Tensor, width: int, height: int) -> dict:
    """The view dict module.render() takes, without an image (an empty [H, W, 0] stands in)."""
    return {"c2w": c2w.float(), "K": K.float(), "image": torch.empty(height, width, 0)}


def scaled_K(K: Tensor, sx: float, sy: float) -> Tensor:
    """Intrinsics of the same camera at another resolution (pixel centres stay at +0.5)."""
    K = K.clone().float()
    K[0] *= sx
    K[1] *= sy
    return K


@torch.no_grad()
def render_labels(module, view: dict, mode: str, query_class: Tensor | None, thing_ids: list[int],
                  groups=None) -> dict[str, Tensor]:
    """maps rgb [H,W,3], depth, alpha, and for label modes class [H,W] / object [H,W] ids.

    query_class [Q (+ S)]: each column's class (`GaussianLabels.query_class`); groups: the run's
    grouping of queries into objects (psplat/predict/objects.py), None = each query an object."""
    if mode not in MODES:
        raise ValueError(f"unknown render mode '{mode}'; expected one of {MODES}")
    heads = tuple(h for h in _HEADS[mode] if h in module.heads)
    view = {k: (v.to(module.device) if torch.is_tensor(v) else v) for k, v in view.items()}
    maps = object_maps(module, view, groups if len(heads) == 2 else None, heads=heads)
    if len(heads) == 2 and query_class is not None:
        things = torch.as_tensor(thing_ids, device=maps["semantic"].device)
        maps["class"], column = query_class_fusion(maps["semantic"], maps["instance_probs"],
                                                   query_class.to(things.device), things)
        maps["object"] = to_object_ids(column, groups)
    return maps


def outline(mask: np.ndarray) -> np.ndarray:
    """[H, W] bool -> its 1-pixel inner boundary."""
    m = np.pad(mask, 1, mode="edge")
    inner = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    return mask & ~inner


def colorize(maps: dict, mode: str, num_classes: int, num_objects: int, opacity: float = 0.5,
             selected: int | None = None, max_depth: float | None = None) -> np.ndarray:
    """maps from render_labels -> [H, W, 3] uint8 picture; the selected object is outlined."""
    rgb = to_uint8(maps["rgb"])
    if mode == "rgb" or ("class" not in maps and mode != "depth"):
        img = rgb
    elif mode == "depth":
        img = depth_to_uint8(maps["depth"] * (maps["alpha"] > 0.05), max_depth)
    elif mode == "semantic":
        img = colorize_labels(maps["class"], num_classes)
    elif mode == "instance":
        img = colorize_labels(maps["object"], num_objects + 1)
    else:  # panoptic: class colours, object boundaries, over RGB
        lab = colorize_labels(maps["class"], num_classes).astype(np.float32)
        img = (opacity * lab + (1 - opacity) * rgb).astype(np.uint8)
        obj = maps["object"].cpu().numpy()
        edges = np.zeros(obj.shape, bool)
        edges[:, 1:] |= obj[:, 1:] != obj[:, :-1]
        edges[1:, :] |= obj[1:, :] != obj[:-1, :]
        img[edges & (obj > 0)] = 255
    if selected and "object" in maps:
        sel = maps["object"].cpu().numpy() == selected
        img = img.copy()
        img[sel] = (0.6 * img[sel] + 0.4 * np.array([255, 255, 0])).astype(np.uint8)
        img[outline(sel)] = (255, 255, 0)
    return np.ascontiguousarray(img)
