"""Channel packing: every group a render blends (RGB, the base's extras, each head) in one tensor.

One rasterizer pass composites all groups at once; `pack` concatenates them in order and
remembers the widths, `unpack` slices the blended image back into named groups.  Only RGB
sees the background colour, so a label or feature channel of an empty pixel stays 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class ChannelLayout:
    names: tuple[str, ...]
    widths: tuple[int, ...]

    @property
    def total(self) -> int:
        return sum(self.widths)

    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, w in zip(self.names, self.widths):
            out[name] = slice(start, start + w)
            start += w
        return out


def pack(groups: list[tuple[str, Tensor]], rgb_background: Tensor) -> tuple[Tensor, Tensor, ChannelLayout]:
    """groups: [(name, [M, C_i])] with "rgb" first -> (channels [M, ΣC], background [ΣC], layout).

    rgb_background [3]: the colour behind the scene; every other channel's background is 0.
    """
    if not groups or groups[0][0] != "rgb" or groups[0][1].shape[-1] != 3:
        raise ValueError("channel groups must start with ('rgb', [M, 3])")
    names = tuple(n for n, _ in groups)
    if len(set(names)) != len(names):
        raise ValueError(f"channel group names must be unique, got {names}")
    channels = torch.cat([g for _, g in groups], dim=-1)
    bg = torch.zeros(channels.shape[-1], device=channels.device, dtype=channels.dtype)
    bg[:3] = rgb_background.to(bg)
    return channels, bg, ChannelLayout(names, tuple(int(g.shape[-1]) for _, g in groups))


def unpack(blended: Tensor, layout: ChannelLayout) -> dict[str, Tensor]:
    """blended [H, W, ΣC] -> {name: [H, W, C_i]}."""
    if blended.shape[-1] != layout.total:
        raise ValueError(f"blended image has {blended.shape[-1]} channels, layout {layout.total}")
    # one split, not a slice per group: each slice's backward zero-fills a whole [H, W, ΣC]
    return dict(zip(layout.names, torch.split(blended, list(layout.widths), dim=-1)))
