"""A toy rasterizer, written as a user would write a plugin: this module plus
tests/plugins/conf/rasterizer/toy.yaml, and no edit anywhere else in psplat.

It is psplat's torch EWA rasterizer that also counts what it draws, so a test can see that the
run really rendered through it (a new backend implements `project` and `render` itself; see
psplat/rasterizers/types.py).
"""

from __future__ import annotations

from torch import Tensor

from psplat.rasterizers.torch_3dgs import TorchRasterizer
from psplat.rasterizers.types import RenderOutput


class CountingRasterizer(TorchRasterizer):
    """Draws the "3dgs" primitive; `renders` counts render() calls over all instances."""

    renders = 0

    def __init__(self, eps2d: float = 0.3):
        super().__init__(eps2d=eps2d)

    def render(self, proj, channels: Tensor, background: Tensor) -> RenderOutput:
        type(self).renders += 1
        return super().render(proj, channels, background)
