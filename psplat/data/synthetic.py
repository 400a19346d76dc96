"""Procedural indoor RGB-D scene with panoptic ground truth and segmenter-like pseudo masks.

The default scene for training, tests and benchmarks, written in the ScanNet export layout
(`scene_writer`) so the one reader serves it and real ScanNet scans alike.

The scene
---------
A closed 6 x 5 x 2.8 m room (world frame: z up, floor at z = 0, room spans x in [0, 6],
y in [0, 5]).  Stuff: wall (four walls, per-wall tint, one striped accent wall, white skirting),
floor (0.6 m tiles with grout), ceiling, rug (a thin slab under the coffee table).  Things, 14
instances of 6 classes, each built from analytic primitives (yaw-rotated boxes, vertical
cylinders, spheres):
    table x2    dining table (top + 4 legs) and a round coffee table (cylinders)
    chair x4    around the dining table, partly tucked under it (table/chair occlusions;
                chairs of one side overlap each other from most viewpoints)
    sofa x1     against the back wall (base, back, arms, two cushions)
    cabinet x2  side by side against the left wall, touching (with metal handles)
    box x3      cardboard boxes on the right: one stacked on another, a third touching them
    lamp x2     floor lamps in the back corners (drum shade / globe shade)
Three picture frames hang on the walls and are *unlabelled* (class 0 = void, instance 0),
mimicking the unannotated clutter of real scans; they are the only void pixels (~2%).
Default 80 frames, GT pixel shares: wall 49%, table 17%, floor 11%, chair 10%, sofa 4%,
cabinet 3%, ceiling 2%, void 2%, rug/box 1%, lamp 0.5%.  Generating it takes ~10 s on 2 cores
(vectorised numpy ray casting, culled per primitive by its projected bounding box).

Appearance is view-independent: albedo from procedural textures evaluated on 3D (object-local)
surface coordinates, hence multi-view consistent -- smooth value noise (walls, fabric,
cardboard), wood rings (tables, cabinets), tiles (floor), stripes (accent wall, rug), a
per-instance base colour -- times Lambertian shading by two fixed directional lights plus
ambient; lamp shades add a constant glow.  Textures are kept low-frequency (features of
several pixels at 160x120) and colour is rendered with supersample x supersample samples per
pixel (box filter), so edges are anti-aliased like a real camera's.

The camera (60 deg horizontal FoV, square pixels, principal point at the image centre) follows
a smooth path of `loops` (1.3) loops on an ellipse around the room centre at 1.2-1.7 m height,
looking across the room at the opposite side with smoothly varying yaw and pitch (some frames
see the ceiling), plus small per-frame handheld jitter; the last 0.3 loop revisits the start.
Depth is the camera-space z in uint16 millimetres with Kinect-like noise (std depth_noise *
z^2) and holes at a share of depth-discontinuity pixels; labels and depth are sampled at pixel
centres.  Every 5th frame (index % 5 == 2) is held out for test in splits.json.

Pseudo masks come from `pseudo_masks.make_pseudo_masks` (per-frame permuted ids, boundary
jitter, class flips, misses, merges of touching same-class instances).

    python -m psplat.data.synthetic --out DIR [--width 160 --height 120 --frames 80 --seed 0]

writes one (plus DIR/preview.png: RGB | depth | GT panoptic | pseudo panoptic) and prints a
summary; `ensure_synthetic_scene(cache_dir, **overrides)` is the cached entry point.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import cv2
import numpy as np

from psplat.data import scene_writer
from psplat.data.classes import ClassInfo, ClassTable
from psplat.data.pseudo_masks import PseudoMaskNoise, make_pseudo_masks
from psplat.data.scene_reader import default_split

# Bump whenever the generated content changes for a given config, so cached scenes regenerate.
GENERATOR_VERSION = 1

ROOM = (6.0, 5.0, 2.8)  # metres, x (width), y (depth), z (height)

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
_CLS = MappingProxyType({c.name: c.id for c in CLASSES.classes})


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
        text = json.dumps({"version": GENERATOR_VERSION, "config": dataclasses.asdict(self)},
                          sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:16]


# ============================================================================ layout

# Primitive kinds and materials are small ints so per-hit parameters can be gathered by index.
ROOM_FACE, BOX, CYLINDER, SPHERE = 0, 1, 2, 3
MATERIALS = ("wall", "accent_wall", "floor", "ceiling", "wood", "paint", "fabric", "cardboard",
             "metal", "shade", "rug", "painting")
_MAT = MappingProxyType({name: i for i, name in enumerate(MATERIALS)})


@dataclass
class Primitive:
    kind: int  # BOX | CYLINDER | SPHERE
    center: np.ndarray  # [3] world
    half: np.ndarray  # [3] box half extents (local axes); cylinder (r, r, half height); sphere (r, r, r)
    yaw: float  # rotation about world z (boxes only)
    material: str
    color_a: np.ndarray  # [3] albedo in [0, 1]
    color_b: np.ndarray  # [3] secondary albedo (grain, stripes, border...)


@dataclass
class SceneObject:
    name: str
    class_id: int  # 0 = void (unlabelled clutter)
    instance_id: int  # 1.. for things, 0 for stuff/void
    frame_center: np.ndarray  # [3] texture frame origin (textures follow the object)
    frame_yaw: float
    extent: np.ndarray  # [3] half extents of the object in its frame (rug border, painting frame)
    primitives: list[Primitive]


@dataclass(frozen=True, eq=False)
class Layout:
    """The scene's objects plus flat per-primitive tables over P primitives (0..5 = room faces:
    x = 0, x = W, y = 0, y = D walls, floor, ceiling), gathered by index at render time."""

    objects: list[SceneObject]
    kind: np.ndarray  # [P] int: ROOM_FACE | BOX | CYLINDER | SPHERE
    center: np.ndarray  # [P, 3]
    half: np.ndarray  # [P, 3]
    yaw: np.ndarray  # [P]
    corners: np.ndarray  # [P, 8, 3] world corners of a box enclosing each primitive (culling)
    material: np.ndarray  # [P] int index into MATERIALS
    color_a: np.ndarray  # [P, 3]
    color_b: np.ndarray  # [P, 3]
    tex_center: np.ndarray  # [P, 3] texture frame (the owning object's)
    tex_yaw: np.ndarray  # [P]
    tex_extent: np.ndarray  # [P, 3]
    tex_seed: np.ndarray  # [P] int
    class_id: np.ndarray  # [P] int
    instance_id: np.ndarray  # [P] int


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _jitter_color(rng: np.random.Generator, rgb, amount: float = 0.06) -> np.ndarray:
    return np.clip(np.asarray(rgb, dtype=np.float64) * (1.0 + rng.uniform(-amount, amount, 3)), 0, 1)


def _make_object(name, cls, inst, center, yaw, parts, extent=(0.5, 0.5, 0.5)) -> SceneObject:
    """parts: (kind, local_center, half, local_yaw, material, color_a, color_b) in the object frame."""
    center = np.asarray(center, dtype=np.float64)
    R = _rot_z(yaw)
    prims = []
    for kind, lc, half, lyaw, mat, ca, cb in parts:
        prims.append(Primitive(kind, center + R @ np.asarray(lc, dtype=np.float64),
                               np.asarray(half, dtype=np.float64), float(yaw + lyaw), mat,
                               np.asarray(ca, dtype=np.float64), np.asarray(cb, dtype=np.float64)))
    return SceneObject(name, _CLS.get(cls, 0), inst, center, float(yaw),
                       np.asarray(extent, dtype=np.float64), prims)


def _chair(inst, center, yaw, color):
    leg = (0.02, 0.02, 0.215)
    dark = color * 0.55
    parts = [(BOX, (0, 0, 0.45), (0.21, 0.21, 0.025), 0, "paint", color, color * 0.8),
             (BOX, (0, 0.19, 0.71), (0.21, 0.02, 0.24), 0, "paint", color, color * 0.8)]
    parts += [(BOX, (sx * 0.18, sy * 0.18, 0.215), leg, 0, "paint", dark, dark)
              for sx in (-1, 1) for sy in (-1, 1)]
    return _make_object(f"chair_{inst}", "chair", inst, center, yaw, parts, (0.21, 0.21, 0.48))


def _dining_table(inst, center, yaw, wood_a, wood_b):
    parts = [(BOX, (0, 0, 0.75), (0.7, 0.4, 0.02), 0, "wood", wood_a, wood_b)]
    parts += [(BOX, (sx * 0.64, sy * 0.34, 0.365), (0.025, 0.025, 0.365), 0, "wood", wood_b, wood_a)
              for sx in (-1, 1) for sy in (-1, 1)]
    return _make_object(f"table_{inst}", "table", inst, center, yaw, parts, (0.7, 0.4, 0.385))


def _coffee_table(inst, center, wood_a, wood_b):
    parts = [(CYLINDER, (0, 0, 0.44), (0.38, 0.38, 0.02), 0, "wood", wood_a, wood_b),
             (CYLINDER, (0, 0, 0.225), (0.05, 0.05, 0.195), 0, "wood", wood_b, wood_a),
             (CYLINDER, (0, 0, 0.015), (0.22, 0.22, 0.015), 0, "wood", wood_b, wood_a)]
    return _make_object(f"table_{inst}", "table", inst, center, 0.0, parts, (0.38, 0.38, 0.23))


def _sofa(inst, center, yaw, fabric):
    darker = fabric * 0.8
    parts = [(BOX, (0, 0, 0.2), (1.0, 0.42, 0.2), 0, "fabric", darker, darker),
             (BOX, (0, 0.3, 0.62), (1.0, 0.12, 0.23), 0, "fabric", fabric, darker),
             (BOX, (-0.41, -0.08, 0.46), (0.39, 0.33, 0.06), 0, "fabric", fabric, darker),
             (BOX, (0.41, -0.08, 0.46), (0.39, 0.33, 0.06), 0, "fabric", fabric, darker),
             (BOX, (-0.89, 0, 0.55), (0.11, 0.42, 0.14), 0, "fabric", darker, darker),
             (BOX, (0.89, 0, 0.55), (0.11, 0.42, 0.14), 0, "fabric", darker, darker)]
    return _make_object(f"sofa_{inst}", "sofa", inst, center, yaw, parts, (1.0, 0.42, 0.43))


def _cabinet(inst, center, yaw, height, wood_a, wood_b):
    metal = np.array([0.75, 0.75, 0.78])
    hz = height / 2
    parts = [(BOX, (0, 0, hz), (0.4, 0.23, hz), 0, "wood", wood_a, wood_b),
             (BOX, (-0.06, -0.245, 0.62 * height), (0.012, 0.015, 0.07), 0, "metal", metal, metal),
             (BOX, (0.06, -0.245, 0.62 * height), (0.012, 0.015, 0.07), 0, "metal", metal, metal)]
    return _make_object(f"cabinet_{inst}", "cabinet", inst, center, yaw, parts, (0.4, 0.23, hz))


def _box(inst, center, yaw, half, color):
    tape = np.clip(color * 1.25 + 0.08, 0, 1)
    return _make_object(f"box_{inst}", "box", inst, center, yaw,
                        [(BOX, (0, 0, 0), half, 0, "cardboard", color, tape)], half)


def _lamp(inst, center, globe: bool, shade_color):
    metal = np.array([0.22, 0.22, 0.24])
    top = 1.3 if globe else 1.42
    parts = [(CYLINDER, (0, 0, 0.015), (0.16, 0.16, 0.015), 0, "metal", metal, metal),
             (CYLINDER, (0, 0, 0.03 + top / 2), (0.018, 0.018, top / 2), 0, "metal", metal, metal)]
    if globe:
        parts.append((SPHERE, (0, 0, 1.5), (0.2, 0.2, 0.2), 0, "shade", shade_color, shade_color))
    else:
        parts.append((CYLINDER, (0, 0, 1.55), (0.22, 0.22, 0.16), 0, "shade", shade_color, shade_color))
    return _make_object(f"lamp_{inst}", "lamp", inst, center, 0.0, parts, (0.22, 0.22, 0.85))


def _painting(name, center, yaw, half_w, half_h, rng):
    a, b = rng.uniform(0.15, 0.95, 3), rng.uniform(0.15, 0.95, 3)
    return _make_object(name, "void", 0, center, yaw,
                        [(BOX, (0, 0, 0), (half_w, 0.012, half_h), 0, "painting", a, b)],
                        (half_w, 0.012, half_h))


def build_layout(seed: int) -> Layout:
    """The room's objects for a seed (fixed arrangement, seed-jittered placement and colours)."""
    rng = np.random.default_rng([int(seed), 7])
    W, D, _ = ROOM
    j = lambda s: rng.uniform(-s, s)  # noqa: E731  small placement jitter
    wood_a, wood_b = _jitter_color(rng, (0.58, 0.40, 0.24)), _jitter_color(rng, (0.42, 0.27, 0.15))
    objects: list[SceneObject] = []
    inst = iter(range(1, 100))

    # Dining table with four chairs (two per long side, partly tucked under the top).
    tx, ty = 2.8 + j(0.05), 2.2 + j(0.05)
    objects.append(_dining_table(next(inst), (tx, ty, 0), j(0.05), wood_a, wood_b))
    palette = [(0.70, 0.22, 0.18), (0.20, 0.35, 0.65), (0.25, 0.55, 0.30), (0.80, 0.65, 0.20)]
    order = rng.permutation(4)
    seats = [(-0.36, -0.6, np.pi), (0.36, -0.6, np.pi), (-0.36, 0.6, 0.0), (0.36, 0.6, 0.0)]
    for k, (dx, dy, yaw) in enumerate(seats):
        pulled = 0.12 if k == 3 else 0.0  # one chair pulled out and turned, as in a lived-in room
        objects.append(_chair(next(inst), (tx + dx + j(0.03), ty + dy + np.sign(dy) * pulled, 0),
                              yaw + j(0.12) + (0.5 if k == 3 else 0.0),
                              _jitter_color(rng, palette[order[k]])))
    # Coffee table on the rug, sofa against the back wall.
    objects.append(_coffee_table(next(inst), (3.3 + j(0.05), 3.6 + j(0.03), 0),
                                 _jitter_color(rng, wood_b), _jitter_color(rng, wood_a)))
    fabric = _jitter_color(rng, [(0.25, 0.45, 0.48), (0.45, 0.45, 0.50), (0.65, 0.52, 0.22)][rng.integers(3)])
    objects.append(_sofa(next(inst), (3.0 + j(0.1), D - 0.43, 0), 0.0, fabric))
    # Two touching cabinets against the left wall (front faces +x).
    for k, (cy, height) in enumerate(((1.4, 1.0), (2.2, 1.2))):
        objects.append(_cabinet(next(inst), (0.235, cy, 0), np.pi / 2, height,
                                _jitter_color(rng, wood_a * (1.1 if k else 0.9)), wood_b))
    # Cardboard boxes on the right: B stacked on A, C touching A.
    card = (0.62, 0.46, 0.30)
    objects.append(_box(next(inst), (5.62, 1.4, 0.2), 0.08 + j(0.03), (0.25, 0.25, 0.2),
                        _jitter_color(rng, card)))
    objects.append(_box(next(inst), (5.6 + j(0.02), 1.42, 0.57), 0.35 + j(0.1), (0.2, 0.2, 0.17),
                        _jitter_color(rng, card)))
    objects.append(_box(next(inst), (5.6, 1.925, 0.22), -0.05 + j(0.03), (0.22, 0.27, 0.22),
                        _jitter_color(rng, card)))
    # Floor lamps in the back corners.
    cream = np.array([0.95, 0.90, 0.75])
    objects.append(_lamp(next(inst), (0.4, D - 0.4, 0), False, _jitter_color(rng, cream, 0.03)))
    objects.append(_lamp(next(inst), (W - 0.45, D - 0.5, 0), True, _jitter_color(rng, cream, 0.03)))

    # Stuff inside the room: a rug (thin slab) under the coffee table.
    rug_a, rug_b = _jitter_color(rng, (0.60, 0.25, 0.22)), _jitter_color(rng, (0.85, 0.78, 0.60))
    objects.append(_make_object("rug", "rug", 0, (3.3, 3.6, 0.004), 0.0,
                                [(BOX, (0, 0, 0), (1.1, 0.65, 0.004), 0, "rug", rug_a, rug_b)],
                                (1.1, 0.65, 0.004)))
    # Unlabelled picture frames (void) on three walls.
    objects.append(_painting("painting_front", (3.2 + j(0.2), 0.012, 1.55), 0.0, 0.5, 0.35, rng))
    objects.append(_painting("painting_left", (0.012, 1.8, 1.75), np.pi / 2, 0.45, 0.3, rng))
    objects.append(_painting("painting_right", (W - 0.012, 3.4, 1.5), np.pi / 2, 0.4, 0.3, rng))

    tints = [_jitter_color(rng, (0.80, 0.78, 0.70), 0.05) for _ in range(4)]
    wall_a = np.array(tints + [(0.70, 0.66, 0.60), (0.92, 0.92, 0.90)])
    wall_b = np.array([(0.95, 0.95, 0.93)] * 4 + [(0.52, 0.46, 0.40), (0.92, 0.92, 0.90)])
    wall_b[3] = _jitter_color(rng, (0.55, 0.65, 0.70))  # accent stripes on the back wall (y = D)
    return _flatten(objects, wall_a, wall_b)


def _prim_corners(p: Primitive) -> np.ndarray:
    """-> [8, 3] corners of a box enclosing the primitive."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    local = signs * p.half
    R = _rot_z(p.yaw) if p.kind == BOX else np.eye(3)
    return p.center + local @ R.T


def _flatten(objects: list[SceneObject], wall_a: np.ndarray, wall_b: np.ndarray) -> Layout:
    """Flat per-primitive tables (room faces 0..5 first). wall_a/b: [6, 3] room face colours."""
    W, D, H = ROOM
    rows = []
    for f in range(6):  # room faces: x=0, x=W, y=0, y=D, floor, ceiling
        cls = _CLS["wall"] if f < 4 else (_CLS["floor"] if f == 4 else _CLS["ceiling"])
        mat = "accent_wall" if f == 3 else ("wall" if f < 4 else ("floor" if f == 4 else "ceiling"))
        rows.append(dict(kind=ROOM_FACE, center=np.zeros(3), half=np.array([W, D, H]), yaw=0.0,
                         corners=np.zeros((8, 3)), material=_MAT[mat], color_a=wall_a[f],
                         color_b=wall_b[f], tex_center=np.zeros(3), tex_yaw=0.0,
                         tex_extent=np.array([W, D, H]) / 2, class_id=cls, instance_id=0))
    for obj in objects:
        for p in obj.primitives:
            rows.append(dict(kind=p.kind, center=p.center, half=p.half, yaw=p.yaw,
                             corners=_prim_corners(p), material=_MAT[p.material], color_a=p.color_a,
                             color_b=p.color_b, tex_center=obj.frame_center, tex_yaw=obj.frame_yaw,
                             tex_extent=obj.extent, class_id=obj.class_id, instance_id=obj.instance_id))
    table = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    return Layout(objects=objects, tex_seed=np.arange(len(rows), dtype=np.int64) * 7919 + 13, **table)


# ============================================================================ ray casting

def _hit_room(eye: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exit of the rays from inside the room box. d: [N, 3] -> (t [N], face [N] in 0..5)."""
    hi = np.array(ROOM)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_axes = np.where(d > 0, (hi - eye) / d, np.where(d < 0, -eye / d, np.inf))
    axis = np.argmin(t_axes, axis=1)
    t = t_axes[np.arange(len(d)), axis]
    face = axis * 2 + (d[np.arange(len(d)), axis] > 0)
    return t, face


def _hit_box(eye, d, center, half, yaw, eps=1e-6) -> np.ndarray:
    """Slab test against one yaw-rotated box. d: [N, 3] -> t [N] (inf = miss)."""
    c, s = np.cos(yaw), np.sin(yaw)
    rel = eye - center
    o = (c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], rel[2])
    dl = (d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c, d[:, 2])
    tmin, tmax = np.full(len(d), -np.inf), np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):  # per-axis element-wise ops beat reductions over a length-3 axis
            inv = 1.0 / dl[k]
            t1, t2 = (-half[k] - o[k]) * inv, (half[k] - o[k]) * inv
            tmin = np.maximum(tmin, np.minimum(t1, t2))
            tmax = np.minimum(tmax, np.maximum(t1, t2))
    hit = (tmax >= tmin) & (tmin > eps)  # NaN (ray in a slab plane) compares False: a miss
    return np.where(hit, tmin, np.inf)


def _hit_cylinder(eye, d, center, radius, half_h, eps=1e-6) -> np.ndarray:
    """Vertical capped cylinder. d: [N, 3] -> t [N] (inf = miss)."""
    px, py = eye[0] - center[0], eye[1] - center[1]
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    z0, z1 = center[2] - half_h, center[2] + half_h
    a = dx * dx + dy * dy
    b = 2 * (dx * px + dy * py)
    cc = px * px + py * py - radius * radius
    disc = b * b - 4 * a * cc
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
        z = eye[2] + t_side * dz
        side_ok = (disc >= 0) & (a > 0) & (t_side > eps) & (z >= z0) & (z <= z1)
        best = np.where(side_ok, t_side, np.inf)
        for zc in (z0, z1):
            t_cap = (zc - eye[2]) / dz
            rx, ry = px + t_cap * dx, py + t_cap * dy
            cap_ok = (t_cap > eps) & (rx * rx + ry * ry <= radius * radius)
            best = np.minimum(best, np.where(cap_ok, t_cap, np.inf))
    return best


def _hit_sphere(eye, d, center, radius, eps=1e-6) -> np.ndarray:
    """d: [N, 3] -> t [N] of the first positive intersection (inf = miss)."""
    rel = eye - center
    a = (d * d).sum(-1)
    b = 2 * d @ rel
    cc = rel @ rel - radius * radius
    disc = b * b - 4 * a * cc
    t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    return np.where((disc >= 0) & (t > eps), t, np.inf)


def _hit_primitive(layout: Layout, p: int, eye, d) -> np.ndarray:
    """Ray parameter of primitive p for rays d: [N, 3] -> [N]."""
    kind, center, half = layout.kind[p], layout.center[p], layout.half[p]
    if kind == BOX:
        return _hit_box(eye, d, center, half, layout.yaw[p])
    if kind == CYLINDER:
        return _hit_cylinder(eye, d, center, half[0], half[2])
    return _hit_sphere(eye, d, center, half[0])


def _screen_rect(corners, w2c, K, h, w) -> tuple[int, int, int, int] | None:
    """Pixel rectangle (v0, v1, u0, u1) covering the projected box; full image if it reaches
    behind the camera; None if it is entirely out of view."""
    cam = corners @ w2c[:3, :3].T + w2c[:3, 3]
    if (cam[:, 2] <= 0).all():
        return None
    if (cam[:, 2] < 0.05).any():
        return 0, h, 0, w
    u = K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2]
    v = K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]
    # Pixel i has its centre at i + 0.5: it is covered if umin <= i + 0.5 <= umax.
    u0, u1 = max(int(np.floor(u.min() - 0.5)), 0), min(int(np.ceil(u.max() - 0.5)) + 1, w)
    v0, v1 = max(int(np.floor(v.min() - 0.5)), 0), min(int(np.ceil(v.max() - 0.5)) + 1, h)
    if u0 >= u1 or v0 >= v1:
        return None
    return v0, v1, u0, u1


def cast_rays(layout: Layout, c2w: np.ndarray, K: np.ndarray, h: int, w: int):
    """Render the pixel-centre rays of an h x w image.

    -> (depth [h, w] camera z in metres, prim [h, w] global primitive id, points [h, w, 3] world).
    """
    v, u = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
    cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    # Camera-space directions with z = 1, so the ray parameter t *is* the z-depth.
    d = cam @ c2w[:3, :3].T  # [h, w, 3]
    eye = c2w[:3, 3]
    w2c = np.linalg.inv(c2w)
    t, prim = _hit_room(eye, d.reshape(-1, 3))
    t, prim = t.reshape(h, w), prim.reshape(h, w).astype(np.int64)
    # Cull per primitive by its projected bounding box: a chair leg then costs a few pixels'
    # worth of ray tests instead of the whole chair's (or image's).
    for p in range(6, len(layout.kind)):
        rect = _screen_rect(layout.corners[p], w2c, K, h, w)
        if rect is None:
            continue
        v0, v1, u0, u1 = rect
        t_p = _hit_primitive(layout, p, eye, d[v0:v1, u0:u1].reshape(-1, 3)).reshape(v1 - v0, u1 - u0)
        closer = t_p < t[v0:v1, u0:u1]
        t[v0:v1, u0:u1][closer] = t_p[closer]
        prim[v0:v1, u0:u1][closer] = p
    return t, prim, eye + t[..., None] * d


# ============================================================================ appearance

def _hash01(ix, iy, iz, seed) -> np.ndarray:
    """Integer lattice hash -> float in [0, 1) (all int64; products stay below 2^63)."""
    h = (ix * 374761393 + iy * 668265263 + iz * 1274126177 + seed * 144665) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1103515245) & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return h.astype(np.float64) / 4294967296.0


def value_noise(p: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Smooth 3D value noise in [0, 1]. p: [N, 3] (lattice spacing 1), seed: [N] int -> [N]."""
    f = np.floor(p)
    i = f.astype(np.int64)
    w = p - f
    w = w * w * (3 - 2 * w)  # smoothstep: C1-continuous across lattice cells
    out = np.zeros(len(p))
    for cx in (0, 1):
        wx = w[:, 0] if cx else 1 - w[:, 0]
        for cy in (0, 1):
            wy = w[:, 1] if cy else 1 - w[:, 1]
            for cz in (0, 1):
                wz = w[:, 2] if cz else 1 - w[:, 2]
                out += wx * wy * wz * _hash01(i[:, 0] + cx, i[:, 1] + cy, i[:, 2] + cz, seed)
    return out


def fbm(p: np.ndarray, seed: np.ndarray, octaves: int = 3) -> np.ndarray:
    """Fractal sum of value noise, centred: roughly in [-0.5, 0.5]. p: [N, 3] -> [N]."""
    total, norm, amp = np.zeros(len(p)), 0.0, 1.0
    for o in range(octaves):
        total += amp * (value_noise(p * (2.0 ** o), seed + 101 * o) - 0.5)
        norm += amp
        amp *= 0.5
    return total / norm


def _mix(a, b, t):
    return a + (b - a) * t[:, None]


def _albedo(material: int, q, a, b, ext, seed, zw) -> np.ndarray:
    """Albedo [N, 3] of one material. q: [N, 3] texture-frame coords, a/b: [N, 3] colours,
    ext: [N, 3] object half extents, seed: [N], zw: [N] world height."""
    name = MATERIALS[material]
    if name in ("wall", "accent_wall"):
        base = a * (1 + 0.22 * fbm(q * 1.3, seed))[:, None]
        if name == "accent_wall":  # soft vertical stripes, ~0.45 m period
            s = 0.5 + 0.5 * np.sin(2 * np.pi * (q[:, 0] + q[:, 1]) / 0.45)
            base = _mix(base, b, 0.45 * s)
            b = np.full_like(b, 0.95)
        return np.where((zw < 0.1)[:, None], b * 0.97, base)  # skirting board
    if name == "floor":
        tile = 0.6
        ix, iy = np.floor(q[:, 0] / tile).astype(np.int64), np.floor(q[:, 1] / tile).astype(np.int64)
        base = np.where(((ix + iy) % 2 == 0)[:, None], a, _mix(a, b, np.full(len(q), 0.35)))
        base = base * (0.92 + 0.16 * _hash01(ix, iy, 0, seed))[:, None]
        base = base * (1 + 0.15 * fbm(q * 2.0, seed))[:, None]
        fx, fy = q[:, 0] / tile - ix, q[:, 1] / tile - iy
        edge = np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) * tile
        return np.where((edge < 0.012)[:, None], b * 0.8, base)  # grout lines
    if name == "ceiling":
        return a * (1 + 0.08 * fbm(q * 1.0, seed))[:, None]
    if name == "wood":  # rings around the local x axis, distorted by noise
        r = np.sqrt((q[:, 1] + 0.9) ** 2 + (q[:, 2] + 0.35) ** 2) + 0.05 * fbm(q * 3.0, seed)
        g = (0.5 + 0.5 * np.sin(2 * np.pi * r / 0.14)) ** 1.5
        return _mix(a, b, 0.75 * g) * (1 + 0.1 * fbm(q * 4.0, seed + 1))[:, None]
    if name == "paint":
        return a * (1 + 0.15 * fbm(q * 3.0, seed))[:, None]
    if name == "fabric":
        return a * (1 + 0.3 * fbm(q * 3.0, seed))[:, None]
    if name == "cardboard":
        base = a * (1 + 0.25 * fbm(q * 3.0, seed))[:, None]
        return np.where((np.abs(q[:, 0]) < 0.035)[:, None], b, base)  # packing tape over the top
    if name == "metal":
        return a * (1 + 0.1 * fbm(q * 2.0, seed))[:, None]
    if name == "shade":
        return a * (1 + 0.08 * fbm(q * 4.0, seed))[:, None]
    if name == "rug":
        border = np.maximum(np.abs(q[:, 0]) / ext[:, 0], np.abs(q[:, 1]) / ext[:, 1]) > 0.84
        s = 0.5 + 0.5 * np.sin(2 * np.pi * q[:, 0] / 0.36)
        body = _mix(a, a * 0.55, s) * (1 + 0.15 * fbm(q * 3.0, seed))[:, None]
        return np.where(border[:, None], b, body)
    if name == "painting":  # wavy colour bands inside a dark frame
        u, v = q[:, 0], q[:, 2]
        frame = np.maximum(np.abs(u) / ext[:, 0], np.abs(v) / ext[:, 2]) > 0.86
        s = 0.5 + 0.5 * np.sin(2 * np.pi * (u / 0.3 + 0.6 * np.sin(2 * np.pi * v / 0.45)))
        return np.where(frame[:, None], np.array([0.22, 0.15, 0.1]), _mix(a, b, s))
    raise ValueError(f"unknown material {name}")


def _normals(layout: Layout, prim: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Outward (camera-facing) world normals of hit points. prim: [N], points: [N, 3] -> [N, 3]."""
    kind = layout.kind[prim]
    n = np.zeros_like(points)
    room = kind == ROOM_FACE
    face = prim[room]  # room faces are primitives 0..5: inward normals
    n[room, face // 2] = np.where(face % 2 == 0, 1.0, -1.0)
    boxes = kind == BOX
    if boxes.any():
        c, s = np.cos(layout.yaw[prim[boxes]]), np.sin(layout.yaw[prim[boxes]])
        rel = points[boxes] - layout.center[prim[boxes]]
        local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], -1)
        axis = np.argmax(np.abs(local) / layout.half[prim[boxes]], axis=1)
        nl = np.zeros_like(local)
        nl[np.arange(len(local)), axis] = np.sign(local[np.arange(len(local)), axis])
        n[boxes] = np.stack([c * nl[:, 0] - s * nl[:, 1], s * nl[:, 0] + c * nl[:, 1], nl[:, 2]], -1)
    cyl = kind == CYLINDER
    if cyl.any():
        rel = points[cyl] - layout.center[prim[cyl]]
        half = layout.half[prim[cyl]]
        radial = np.hypot(rel[:, 0], rel[:, 1])
        cap = np.abs(rel[:, 2]) / half[:, 2] > radial / half[:, 0]
        side = np.stack([rel[:, 0], rel[:, 1], np.zeros(len(rel))], -1) / np.maximum(radial, 1e-9)[:, None]
        top = np.stack([np.zeros(len(rel)), np.zeros(len(rel)), np.sign(rel[:, 2])], -1)
        n[cyl] = np.where(cap[:, None], top, side)
    sph = kind == SPHERE
    if sph.any():
        rel = points[sph] - layout.center[prim[sph]]
        n[sph] = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    return n


_LIGHT_KEY = np.array([0.35, 0.25, 0.9]) / np.linalg.norm([0.35, 0.25, 0.9])
_LIGHT_FILL = np.array([-0.6, -0.5, 0.3]) / np.linalg.norm([-0.6, -0.5, 0.3])


def shade(layout: Layout, prim: np.ndarray, points: np.ndarray) -> np.ndarray:
    """View-independent colour of hit points. prim: [N], points: [N, 3] world -> [N, 3] in [0, 1]."""
    n = _normals(layout, prim, points)
    c, s = np.cos(layout.tex_yaw[prim]), np.sin(layout.tex_yaw[prim])
    rel = points - layout.tex_center[prim]
    q = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], -1)
    albedo = np.zeros_like(points)
    mats = layout.material[prim]
    for m in np.unique(mats):
        sel = mats == m
        ps = prim[sel]
        albedo[sel] = _albedo(int(m), q[sel], layout.color_a[ps], layout.color_b[ps],
                              layout.tex_extent[ps], layout.tex_seed[ps], points[sel, 2])
    light = 0.42 + 0.45 * np.maximum(n @ _LIGHT_KEY, 0) + 0.22 * np.maximum(n @ _LIGHT_FILL, 0)
    glow = np.where(mats == _MAT["shade"], 0.3, 0.0)  # lamp shades are lit from inside
    return np.clip(albedo * light[:, None] + glow[:, None], 0.0, 1.0)


# ============================================================================ cameras

def intrinsics(config: SyntheticSceneConfig) -> np.ndarray:
    """-> [3, 3] pinhole K, square pixels, principal point at the image centre."""
    fx = config.width / (2 * np.tan(np.radians(config.hfov_deg) / 2))
    return np.array([[fx, 0, config.width / 2], [0, fx, config.height / 2], [0, 0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """-> [4, 4] camera-to-world, OpenCV axes (x right, y down, z forward), world z up."""
    fwd = target - eye
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    c2w = np.eye(4)
    c2w[:3, :3] = np.stack([right, down, fwd], axis=1)
    c2w[:3, 3] = eye
    return c2w


def _small_rotation(rng: np.random.Generator, std_deg: float) -> np.ndarray:
    """Random rotation with angle ~ N(0, std) about a random axis (Rodrigues)."""
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    angle = np.radians(std_deg) * rng.standard_normal()
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def camera_path(config: SyntheticSceneConfig) -> np.ndarray:
    """-> [F, 4, 4] camera-to-world poses: `loops` loops on an ellipse, looking across the room."""
    rng = np.random.default_rng([int(config.seed), 11])
    W, D, _ = ROOM
    cx, cy = W / 2, D / 2
    phase = rng.uniform(0, 2 * np.pi, 6)
    theta0 = rng.uniform(0, 2 * np.pi)
    poses = []
    for i in range(config.num_frames):
        s = i / (config.num_frames - 1)
        theta = theta0 + 2 * np.pi * config.loops * s
        rho = 1 + 0.1 * np.sin(3 * theta + phase[0])
        eye = np.array([cx + 1.65 * rho * np.cos(theta), cy + 1.2 * rho * np.sin(theta),
                        1.45 + 0.22 * np.sin(2 * np.pi * 2.3 * s + phase[1])])
        psi = theta + np.pi + 0.65 * np.sin(2 * np.pi * 3.1 * s + phase[2])  # look across the room
        target = np.array([cx + 1.6 * np.cos(psi), cy + 1.3 * np.sin(psi),
                           0.8 + 0.55 * np.sin(2 * np.pi * 1.7 * s + phase[3])])
        c2w = look_at(eye, target)
        c2w[:3, :3] = _small_rotation(rng, config.pose_jitter_deg) @ c2w[:3, :3]
        c2w[:3, 3] += config.pose_jitter_m * rng.standard_normal(3)
        poses.append(c2w)
    return np.stack(poses)


# ============================================================================ frames

@dataclass
class SyntheticScene:
    """In-memory generated scene (F frames of H x W)."""

    config: SyntheticSceneConfig
    layout: Layout
    K: np.ndarray  # [3, 3]
    c2w: np.ndarray  # [F, 4, 4]
    images: np.ndarray  # [F, H, W, 3] uint8
    depths: np.ndarray  # [F, H, W] float32 metres (noisy, holes = 0)
    gt_semantic: np.ndarray  # [F, H, W] int64
    gt_instance: np.ndarray  # [F, H, W] int64
    pseudo_semantic: np.ndarray  # [F, H, W] int64
    pseudo_instance: np.ndarray  # [F, H, W] int64

    @property
    def frame_names(self) -> list[str]:
        return [str(i) for i in range(len(self.c2w))]


def _sensor_depth(z: np.ndarray, config: SyntheticSceneConfig, rng: np.random.Generator) -> np.ndarray:
    """Clean z-depth [H, W] -> sensor-like depth: z^2-scaled noise, holes at discontinuities."""
    out = z + config.depth_noise * z * z * rng.standard_normal(z.shape)
    if config.depth_edge_dropout > 0:
        pad = np.pad(z, 1, mode="edge")
        jump = np.max(np.abs(np.stack([pad[1:-1, 2:], pad[1:-1, :-2], pad[2:, 1:-1], pad[:-2, 1:-1]]) - z),
                      axis=0)
        edge = jump > 0.05 + 0.05 * z
        out[edge & (rng.random(z.shape) < config.depth_edge_dropout)] = 0.0
    return out.astype(np.float32)


def render_frame(layout: Layout, c2w: np.ndarray, config: SyntheticSceneConfig):
    """-> (rgb [H, W, 3] uint8, z-depth [H, W] float64 (clean), semantic [H, W], instance [H, W])."""
    h, w, ss = config.height, config.width, config.supersample
    K = intrinsics(config)
    depth, prim, _ = cast_rays(layout, c2w, K, h, w)
    # Colour: ss x ss sub-pixel rays per pixel, box-filtered (continuous coordinates scale by ss).
    K_ss = K.copy()
    K_ss[:2] *= ss
    _, prim_ss, pts_ss = cast_rays(layout, c2w, K_ss, h * ss, w * ss)
    rgb = shade(layout, prim_ss.ravel(), pts_ss.reshape(-1, 3)).reshape(h, ss, w, ss, 3).mean((1, 3))
    rgb = np.clip(np.round(rgb * 255), 0, 255).astype(np.uint8)
    return rgb, depth, layout.class_id[prim], layout.instance_id[prim]


def generate_scene(config: SyntheticSceneConfig | None = None) -> SyntheticScene:
    """Render every frame of the scene described by config (pure function of config)."""
    config = config or SyntheticSceneConfig()
    layout = build_layout(config.seed)
    poses = camera_path(config)
    frames = [render_frame(layout, c2w, config) for c2w in poses]
    gt_sem = np.stack([f[2] for f in frames]).astype(np.int64)
    gt_inst = np.stack([f[3] for f in frames]).astype(np.int64)
    depths = np.stack([_sensor_depth(f[1], config, np.random.default_rng([int(config.seed), 13, i]))
                       for i, f in enumerate(frames)])
    pseudo = [make_pseudo_masks(gt_sem[i], gt_inst[i], CLASSES, config.noise, config.seed, i)
              for i in range(len(frames))]
    return SyntheticScene(config, layout, intrinsics(config), poses,
                          np.stack([f[0] for f in frames]), depths, gt_sem, gt_inst,
                          np.stack([p[0] for p in pseudo]), np.stack([p[1] for p in pseudo]))


def write_synthetic_scene(scene: SyntheticScene, root: str | Path) -> Path:
    """Write an in-memory scene in the ScanNet layout (plus synthetic_config.json for provenance)."""
    root = Path(root)
    if root.exists() and any(root.iterdir()):
        # Frames of an older, longer scene would survive and be read as part of this one.
        raise FileExistsError(f"{root} is not empty: write the scene into a new or empty folder")
    root.mkdir(parents=True, exist_ok=True)
    scene_writer.write_intrinsics(root, scene.K)
    scene_writer.write_classes(root, CLASSES)
    names = scene.frame_names
    train, test = default_split(names)
    scene_writer.write_splits(root, train, test)
    for i, name in enumerate(names):
        scene_writer.write_frame(root, name, color=scene.images[i], depth=scene.depths[i],
                                 c2w=scene.c2w[i], pseudo_semantic=scene.pseudo_semantic[i],
                                 pseudo_instance=scene.pseudo_instance[i],
                                 gt_semantic=scene.gt_semantic[i], gt_instance=scene.gt_instance[i])
    (root / "synthetic_config.json").write_text(json.dumps(
        {"version": GENERATOR_VERSION, "digest": scene.config.digest(),
         "config": dataclasses.asdict(scene.config)}, indent=1, sort_keys=True))
    return root


def ensure_synthetic_scene(cache_dir: str | Path, **config) -> Path:
    """Generate the scene for these config overrides into cache_dir/<config hash>/ unless present.

    Written into a temporary sibling folder and renamed into place, so a folder under its final
    name is always complete; concurrent callers race harmlessly (the loser discards its copy).
    """
    cfg = SyntheticSceneConfig.from_overrides(**config)
    cache_dir = Path(cache_dir)
    final = cache_dir / cfg.digest()
    if final.is_dir():
        return final
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{cfg.digest()}-", dir=cache_dir))
    try:
        write_synthetic_scene(generate_scene(cfg), tmp)
        try:
            os.rename(tmp, final)
        except OSError:
            if not final.is_dir():  # a real failure, not a lost race
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


# ============================================================================ inspection

def _id_color(key: np.ndarray, salt: int) -> np.ndarray:
    """Deterministic bright colour per integer key. key: [N] -> [N, 3] uint8."""
    rgb = np.stack([_hash01(key, np.full_like(key, c), np.zeros_like(key), np.full_like(key, salt))
                    for c in range(3)], -1)
    return (60 + 195 * rgb).astype(np.uint8)


def colorize_panoptic(semantic: np.ndarray, instance: np.ndarray) -> np.ndarray:
    """[H, W] class + instance ids -> [H, W, 3] uint8: stuff in muted per-class colours, things in
    bright per-(class, instance) colours, void black, segment boundaries dark."""
    semantic, instance = np.asarray(semantic, np.int64), np.asarray(instance, np.int64)
    key = semantic * 100000 + instance
    out = _id_color(key.ravel(), 3).reshape(*key.shape, 3)
    stuff = instance == 0
    out[stuff] = (_id_color(semantic[stuff], 5) * 0.55).astype(np.uint8)
    out[semantic == 0] = 0
    edge = np.zeros(key.shape, bool)
    edge[:, 1:] |= key[:, 1:] != key[:, :-1]
    edge[1:, :] |= key[1:, :] != key[:-1, :]
    out[edge] = out[edge] // 3
    return out


def colorize_depth(depth: np.ndarray, max_depth: float = 6.0) -> np.ndarray:
    """[H, W] metres -> [H, W, 3] uint8 RGB (turbo colour map, invalid black)."""
    d8 = np.clip(np.asarray(depth) / max_depth * 255, 0, 255).astype(np.uint8)
    out = cv2.cvtColor(cv2.applyColorMap(d8, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    out[np.asarray(depth) <= 0] = 0
    return out


def write_preview(root: str | Path, out_path: str | Path, frames: list[int] | None = None,
                  scale: int = 2) -> Path:
    """Montage PNG, one row per frame: RGB | depth | GT panoptic | pseudo panoptic."""
    from psplat.data.scene_reader import load_ground_truth, load_scene  # reader is a consumer here
    scene = load_scene(root)
    if frames is None:
        frames = list(np.linspace(0, scene.num_frames - 1, 4).round().astype(int))
    gt_sem, gt_inst = load_ground_truth(root, [scene.frame_names[i] for i in frames])
    rows = []
    for k, i in enumerate(frames):
        tiles = [(scene.images[i].numpy() * 255).round().astype(np.uint8),
                 colorize_depth(scene.depths[i].numpy()),
                 colorize_panoptic(gt_sem[k].numpy(), gt_inst[k].numpy()),
                 colorize_panoptic(scene.pseudo_semantic[i].numpy(), scene.pseudo_instance[i].numpy())]
        gap = np.full((scene.height, 2, 3), 255, np.uint8)
        rows.append(np.concatenate([t for tile in tiles for t in (tile, gap)][:-1], axis=1))
        rows.append(np.full((2, rows[-1].shape[1], 3), 255, np.uint8))
    montage = np.concatenate(rows[:-1], axis=0)
    montage = cv2.resize(montage, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_path), cv2.cvtColor(montage, cv2.COLOR_RGB2BGR))
    return out_path


def summarize(scene: SyntheticScene) -> str:
    """Human-readable counts: frames, split, classes, instances, GT pixel shares per class."""
    train, test = default_split(scene.frame_names)
    lines = [f"frames: {len(scene.c2w)} ({len(train)} train / {len(test)} test), "
             f"{scene.config.width}x{scene.config.height}, fx={scene.K[0, 0]:.1f}"]
    things = [o for o in scene.layout.objects if o.instance_id > 0]
    per_class = {}
    for o in things:
        per_class.setdefault(CLASSES.names[o.class_id], []).append(o.instance_id)
    stuff, thing_names = [CLASSES.names[i] for i in CLASSES.stuff_ids], [CLASSES.names[i] for i in CLASSES.thing_ids]
    lines.append(f"classes: {CLASSES.num_classes - 1} + void; stuff {stuff}; things {thing_names}")
    seen = set(np.unique(scene.gt_instance)) - {0}
    lines.append(f"instances: {len(things)} ({len(seen)} visible) "
                 + ", ".join(f"{k} x{len(v)}" for k, v in per_class.items()))
    for title, labels in (("GT", scene.gt_semantic), ("pseudo", scene.pseudo_semantic)):
        share = np.bincount(labels.ravel(), minlength=CLASSES.num_classes) / labels.size
        lines.append(f"{title} pixel share: "
                     + ", ".join(f"{n} {100 * c:.1f}%" for n, c in zip(CLASSES.names, share)))
    valid = scene.depths > 0
    lines.append(f"depth: valid {100 * valid.mean():.1f}%, range {scene.depths[valid].min():.2f}-"
                 f"{scene.depths[valid].max():.2f} m")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Generate the synthetic panoptic RGB-D scene.")
    parser.add_argument("--out", required=True, help="scene folder to write (ScanNet layout)")
    parser.add_argument("--width", type=int, default=SyntheticSceneConfig.width)
    parser.add_argument("--height", type=int, default=SyntheticSceneConfig.height)
    parser.add_argument("--frames", type=int, default=SyntheticSceneConfig.num_frames)
    parser.add_argument("--seed", type=int, default=SyntheticSceneConfig.seed)
    parser.add_argument("--preview", default=None, help="montage PNG path (default <out>/preview.png)")
    args = parser.parse_args(argv)
    config = SyntheticSceneConfig(seed=args.seed, width=args.width, height=args.height,
                                  num_frames=args.frames)
    start = time.perf_counter()
    scene = generate_scene(config)
    rendered = time.perf_counter() - start
    root = write_synthetic_scene(scene, args.out)
    preview = write_preview(root, args.preview or root / "preview.png")
    print(summarize(scene))
    print(f"generated in {rendered:.1f} s, written in {time.perf_counter() - start - rendered:.1f} s "
          f"-> {root}\npreview: {preview}")


if __name__ == "__main__":
    main()
