"""Vectorised numpy ray casting of a `Layout`: depth, hit primitive and hit point per pixel."""

from __future__ import annotations

import numpy as np

from psplat.data.synthetic.config import ROOM
from psplat.data.synthetic.layout import BOX, CYLINDER, Layout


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
