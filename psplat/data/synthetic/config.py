"""What the generated scene depends on: its config (a frozen dataclass), class table and room size."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from psplat.data.classes import ClassInfo, ClassTable
from psplat.data.pseudo_masks import NOISE_KINDS, PseudoMaskNoise

# Bump whenever the generated content changes for a given config, so cached scenes regenerate.
GENERATOR_VERSION = 1

ROOM = (6.0, 5.0, 2.8)  # metres, x (width), y (depth), z (height)
LAYOUTS = ("room", "house")

CLASSES = ClassTable((
    ClassInfo(0, "void", False),
    ClassInfo(1, "wall", False),
    ClassInfo(2, "floor", False),
    ClassInfo(3, "ceiling", False),
    ClassInfo(4, "rug", False),
    ClassInfo(5, "chair", True),
    ClassInfo(6, "table", True),
    ClassInfo(7, "sofa", True),
    ClassInfo(8, "cabinet", True),
    ClassInfo(9, "lamp", True),
    ClassInfo(10, "box", True),
))
CLASS_IDS = MappingProxyType({c.name: c.id for c in CLASSES.classes})


@dataclass(frozen=True)
class SyntheticSceneConfig:
    """Everything the generated scene depends on (it is a pure function of this)."""

    seed: int = 0
    """Seeds object placement/colour jitter, the camera path, depth noise and pseudo masks."""
    width: int = 160
    """Image width in pixels."""
    height: int = 120
    """Image height in pixels."""
    num_frames: int = 80
    """Frames along the camera path (>= 2)."""
    hfov_deg: float = 60.0
    """Horizontal field of view; fx = fy = width / (2 tan(hfov / 2)) (ScanNet: ~58 deg)."""
    supersample: int = 2
    """Colour is averaged over supersample^2 samples per pixel (anti-aliasing); 1 = off."""
    loops: float = 1.3
    """Loops of the camera around the room; > 1 makes the end revisit the start."""
    pose_jitter_m: float = 0.01
    """Std of per-frame handheld position jitter (metres)."""
    pose_jitter_deg: float = 0.5
    """Std of per-frame handheld rotation jitter (degrees)."""
    depth_noise: float = 0.001
    """Depth noise std = depth_noise * z^2 metres (1 mm at 1 m, 16 mm at 4 m); 0 = exact."""
    depth_edge_dropout: float = 0.3
    """Share of depth-discontinuity pixels set invalid (0), as real sensors do; 0 = none."""
    noise: PseudoMaskNoise = field(default_factory=PseudoMaskNoise)
    """Pseudo-mask noise model."""
    noise_scale: float = 1.0
    """Multiplier on the noise of kind `noise_kind` (the robustness ladder: 0, 1, 2, 3)."""
    noise_kind: str = "all"
    """What noise_scale scales: all, one pseudo-mask failure (boundary, flip, miss, merge;
    see PseudoMaskNoise.scaled) or depth (depth_noise). "all" scales every one of them."""
    specular: float = 0.0
    """View-dependent appearance: strength of a Blinn-Phong highlight of the key light on
    glossy materials (wood, paint, metal, floor, cardboard); 0 = view-independent (default)."""
    exposure_std: float = 0.0
    """Per-frame exposure changes of the *training* frames: gain = exp(N(0, exposure_std)),
    times a per-channel white balance exp(N(0, exposure_std / 3)). Held-out frames keep the
    nominal exposure, so held-out PSNR measures the recovered radiance; 0 = even exposure."""
    depth_hole_rate: float = 0.0
    """Share of pixels (in smooth blobs, as on dark / shiny / far surfaces of a real sensor)
    whose depth is invalid (0), on top of the edge dropout; 0 = none."""
    depth_max_m: float = 0.0
    """Sensor range: depth beyond it is invalid (0); 0 = unlimited."""
    layout: str = "room"
    """"room": the one furnished room (the default scene). "house": `rooms` furnished rooms side
    by side (the scale benchmark's scene, see `house`), the camera walking through them in turn."""
    rooms: int = 6
    """Rooms of the "house" layout (ignored by "room"); 14 thing instances each."""

    def __post_init__(self):
        if self.width < 8 or self.height < 8:
            raise ValueError(f"image must be at least 8x8, got {self.width}x{self.height}")
        if self.num_frames < 2:
            raise ValueError(f"num_frames must be >= 2, got {self.num_frames}")
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample}")
        if not 10.0 <= self.hfov_deg <= 150.0:
            raise ValueError(f"hfov_deg must be in [10, 150], got {self.hfov_deg}")
        if self.depth_noise < 0 or not 0.0 <= self.depth_edge_dropout <= 1.0:
            raise ValueError("depth_noise must be >= 0 and depth_edge_dropout in [0, 1]")
        if self.noise_kind not in ("all", "depth", *NOISE_KINDS):
            raise ValueError(f"noise_kind must be all, depth or one of {tuple(NOISE_KINDS)}, "
                             f"got '{self.noise_kind}'")
        if self.noise_scale < 0 or self.specular < 0 or self.exposure_std < 0 or self.depth_max_m < 0:
            raise ValueError("noise_scale, specular, exposure_std and depth_max_m must be >= 0")
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got '{self.layout}'")
        if self.layout == "house" and not 1 <= self.rooms <= self.num_frames:
            raise ValueError(f"rooms must be in [1, num_frames={self.num_frames}], got {self.rooms}")
        if not 0.0 <= self.depth_hole_rate < 1.0:
            raise ValueError(f"depth_hole_rate must be in [0, 1), got {self.depth_hole_rate}")

    @property
    def mask_noise(self) -> PseudoMaskNoise:
        """The pseudo-mask noise after noise_scale / noise_kind."""
        if self.noise_kind == "depth" or self.noise_scale == 1.0:
            return self.noise
        return self.noise.scaled(self.noise_scale, self.noise_kind)

    @property
    def sensor_depth_noise(self) -> float:
        """depth_noise after noise_scale / noise_kind."""
        return self.depth_noise * (self.noise_scale if self.noise_kind in ("all", "depth") else 1.0)

    @staticmethod
    def from_overrides(**overrides) -> "SyntheticSceneConfig":
        """Build from keyword overrides; `noise` may be a PseudoMaskNoise or a mapping of its fields."""
        known = {f.name for f in dataclasses.fields(SyntheticSceneConfig)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise TypeError(f"unknown synthetic scene option(s) {unknown}; known: {sorted(known)}")
        noise = overrides.get("noise")
        if isinstance(noise, Mapping):
            overrides["noise"] = PseudoMaskNoise(**dict(noise))
        return SyntheticSceneConfig(**overrides)

    def digest(self) -> str:
        """Hash of the config and generator version: names the cache folder."""
        config = dataclasses.asdict(self)
        # Options added after the first release leave the hash alone at their defaults, so
        # scenes cached before they existed stay valid (their content is unchanged).
        for name, default in _LATER_OPTIONS.items():
            if config[name] == default:
                del config[name]
        text = json.dumps({"version": GENERATOR_VERSION, "config": config}, sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:16]


_LATER_OPTIONS = {f.name: f.default for f in dataclasses.fields(SyntheticSceneConfig)
                  if f.name in ("noise_scale", "noise_kind", "specular", "exposure_std",
                                "depth_hole_rate", "depth_max_m", "layout", "rooms")}
