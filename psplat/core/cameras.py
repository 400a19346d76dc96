"""Pinhole camera used by every rasterizer.

Convention (OpenCV / ScanNet): camera x right, y down, z forward; `viewmat` maps world to
camera coordinates, i.e. it is the inverse of the camera-to-world pose stored in ScanNet's
`pose/<frame>.txt`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class Camera:
    viewmat: Tensor  # [4, 4] world -> camera
    K: Tensor  # [3, 3] intrinsics in pixels (fx, fy, cx, cy); pixel centres at +0.5
    width: int
    height: int
    near: float = 0.01
    far: float = 1e4

    @staticmethod
    def from_c2w(c2w: Tensor, K: Tensor, width: int, height: int) -> "Camera":
        """c2w: [4, 4] camera-to-world pose."""
        return Camera(torch.linalg.inv(c2w), K, int(width), int(height))

    def to(self, device) -> "Camera":
        return Camera(self.viewmat.to(device), self.K.to(device), self.width, self.height,
                      self.near, self.far)
