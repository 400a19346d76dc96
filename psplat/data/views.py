"""One frame of a scene as a view dict: what the model renders and the losses read.

Training (`psplat.train.datamodule`) and prediction (`psplat.predict`) both build views here, so
a view has one shape everywhere. The scene's stacks are compact (psplat.data.frames); indexing
converts one frame at a time to float32 images / metres and int64 ids.
"""

from __future__ import annotations

import torch

from psplat.data.scene_reader import SceneData

VIEW_KEYS = ("image", "depth", "c2w", "K", "pseudo_semantic", "pseudo_instance")


def scene_view(scene: SceneData, i: int) -> dict:
    """Frame i of the scene -> view dict (image [H,W,3], depth [H,W], c2w [4,4], K [3,3], masks [H,W])."""
    return {
        "index": i,
        "name": scene.frame_names[i],
        "image": scene.images[i],
        "depth": scene.depths[i],
        "c2w": scene.c2w[i],
        "K": scene.K[i],
        "pseudo_semantic": scene.pseudo_semantic[i],
        "pseudo_instance": scene.pseudo_instance[i],
    }


@torch.no_grad()
def device_view(scene: SceneData, i: int, device) -> dict:
    """Frame i of the scene as the module's input (`scene_view`), tensors on device."""
    return {k: (v.to(device) if torch.is_tensor(v) else v) for k, v in scene_view(scene, i).items()}
