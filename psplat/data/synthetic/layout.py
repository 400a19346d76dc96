"""The room's objects: analytic primitives (boxes, cylinders, spheres) grouped into labelled
objects, flattened into per-primitive tables that the ray caster and shader gather by index."""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from psplat.data.synthetic.config import CLASS_IDS, ROOM

# Primitive kinds and materials are small ints so per-hit parameters can be gathered by index.
ROOM_FACE, BOX, CYLINDER, SPHERE = 0, 1, 2, 3
MATERIALS = ("wall", "accent_wall", "floor", "ceiling", "wood", "paint", "fabric", "cardboard",
             "metal", "shade", "rug", "painting")
MATERIAL_IDS = MappingProxyType({name: i for i, name in enumerate(MATERIALS)})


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
    return SceneObject(name, CLASS_IDS.get(cls, 0), inst, center, float(yaw),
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


def build_layout(seed: int, stream: tuple[int, ...] = ()) -> Layout:
    """The room's objects for a seed (fixed arrangement, seed-jittered placement and colours).

    stream: extra seed words, so each room of a house is jittered differently (empty: the
    default room)."""
    rng = np.random.default_rng([int(seed), 7, *stream])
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
        cls = CLASS_IDS["wall"] if f < 4 else (CLASS_IDS["floor"] if f == 4 else CLASS_IDS["ceiling"])
        mat = "accent_wall" if f == 3 else ("wall" if f < 4 else ("floor" if f == 4 else "ceiling"))
        rows.append(dict(kind=ROOM_FACE, center=np.zeros(3), half=np.array([W, D, H]), yaw=0.0,
                         corners=np.zeros((8, 3)), material=MATERIAL_IDS[mat], color_a=wall_a[f],
                         color_b=wall_b[f], tex_center=np.zeros(3), tex_yaw=0.0,
                         tex_extent=np.array([W, D, H]) / 2, class_id=cls, instance_id=0))
    for obj in objects:
        for p in obj.primitives:
            rows.append(dict(kind=p.kind, center=p.center, half=p.half, yaw=p.yaw,
                             corners=_prim_corners(p), material=MATERIAL_IDS[p.material], color_a=p.color_a,
                             color_b=p.color_b, tex_center=obj.frame_center, tex_yaw=obj.frame_yaw,
                             tex_extent=obj.extent, class_id=obj.class_id, instance_id=obj.instance_id))
    table = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    return Layout(objects=objects, tex_seed=np.arange(len(rows), dtype=np.int64) * 7919 + 13, **table)
