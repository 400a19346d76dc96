"""Appearance: procedural 3D textures (value noise, wood, tiles, stripes) and fixed lighting."""

from __future__ import annotations

import numpy as np

from psplat.data.synthetic.layout import BOX, CYLINDER, MATERIAL_IDS, MATERIALS, ROOM_FACE, SPHERE, Layout


def hash01(ix, iy, iz, seed) -> np.ndarray:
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
                out += wx * wy * wz * hash01(i[:, 0] + cx, i[:, 1] + cy, i[:, 2] + cz, seed)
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
        base = base * (0.92 + 0.16 * hash01(ix, iy, 0, seed))[:, None]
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


# Glossiness per material for the optional view-dependent highlight (SyntheticSceneConfig.specular):
# (weight, Blinn-Phong exponent). Matte materials (walls, fabric, rug...) have none.
_GLOSS = {"wood": (0.5, 24.0), "paint": (0.8, 40.0), "metal": (1.0, 60.0), "floor": (0.6, 30.0),
          "cardboard": (0.2, 8.0)}
_GLOSS_WEIGHT = np.array([_GLOSS.get(m, (0.0, 1.0))[0] for m in MATERIALS])
_GLOSS_EXP = np.array([_GLOSS.get(m, (0.0, 1.0))[1] for m in MATERIALS])


def specular_highlight(n: np.ndarray, points: np.ndarray, eye: np.ndarray, mats: np.ndarray,
                       strength: float) -> np.ndarray:
    """Blinn-Phong highlight of the key light seen from eye. n, points: [N, 3] -> [N] >= 0."""
    v = eye - points
    v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-9)
    half = v + _LIGHT_KEY
    half = half / np.maximum(np.linalg.norm(half, axis=1, keepdims=True), 1e-9)
    lit = (n @ _LIGHT_KEY) > 0
    return strength * _GLOSS_WEIGHT[mats] * np.where(lit, np.maximum((n * half).sum(1), 0) ** _GLOSS_EXP[mats], 0)


def shade(layout: Layout, prim: np.ndarray, points: np.ndarray, eye: np.ndarray | None = None,
          specular: float = 0.0) -> np.ndarray:
    """Colour of hit points. prim: [N], points: [N, 3] world -> [N, 3] in [0, 1].

    View-independent unless specular > 0 (then eye [3], the camera centre, is needed)."""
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
    glow = np.where(mats == MATERIAL_IDS["shade"], 0.3, 0.0)  # lamp shades are lit from inside
    colour = albedo * light[:, None] + glow[:, None]
    if specular > 0:
        if eye is None:
            raise ValueError("shade(specular > 0) needs the camera centre eye")
        colour = colour + specular_highlight(n, points, np.asarray(eye, float), mats, specular)[:, None]
    return np.clip(colour, 0.0, 1.0)
