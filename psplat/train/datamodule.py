"""Views of a scene for Lightning: one frame per batch, as a dict of tensors.

The scene is held compactly (uint8 RGB, uint16 depth and ids: psplat.data.frames); indexing it
here converts one view at a time to float32 images / metres and int64 ids, so a 3000-frame
scan never exists as float tensors.

The views carry RGB, depth, pose, intrinsics and the *pseudo* masks only: ground truth is
read by the evaluation alone (`SceneData.load_ground_truth`), so the training loop cannot
read it.
"""

from __future__ import annotations

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset

from psplat.data import SceneData
from psplat.data.views import VIEW_KEYS, scene_view  # noqa: F401  (VIEW_KEYS: the views' keys, re-exported)
from psplat.losses.warp import neighbour_frames


class SceneViews(Dataset):
    """Views of the frames `frame_ids`; with `neighbour_offsets`, each view also carries one
    adjacent frame (picked at random among the offsets that exist) for the label warping loss."""

    def __init__(self, scene: SceneData, frame_ids: list[int], neighbour_offsets: list[int] | None = None):
        self.scene = scene
        self.frame_ids = list(frame_ids)
        self.neighbour_offsets = list(neighbour_offsets or [])

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __getitem__(self, k: int) -> dict:
        view = scene_view(self.scene, self.frame_ids[k])
        if self.neighbour_offsets:
            cands = neighbour_frames(self.frame_ids, k, self.neighbour_offsets)
            if cands:
                j = cands[int(torch.randint(len(cands), (1,)))]
                view["neighbour"] = scene_view(self.scene, j)
        return view


class SceneDataModule(L.LightningDataModule):
    def __init__(self, scene: SceneData, val_frames: int = 4, neighbour_offsets: list[int] | None = None):
        super().__init__()
        self.scene = scene
        self.val_frames = val_frames
        self.neighbour_offsets = neighbour_offsets

    def train_dataloader(self):
        # batch_size=None: one view per step, no collation (views differ in nothing but content).
        return DataLoader(SceneViews(self.scene, self.scene.train_ids, self.neighbour_offsets),
                          batch_size=None, shuffle=True, num_workers=0)

    def val_dataloader(self):
        ids = self.scene.test_ids[: self.val_frames] if self.val_frames else self.scene.test_ids
        return DataLoader(SceneViews(self.scene, ids), batch_size=None, shuffle=False, num_workers=0)
