"""Pure-torch 2D Gaussian splatting (2DGS, Huang et al. SIGGRAPH 2024): the CPU reference.

Each primitive is a planar disk: centre p, tangent axes t_u, t_v (rotation columns 0, 1),
scales s_u, s_v (``scales[:, :2]``; ``scales[:, 2]`` is ignored), normal n = t_u x t_v
(rotation column 2).  The rules follow gsplat 1.5.3's ``rasterize_to_pixels_2dgs`` and the
2DGS reference CUDA code, so the gsplat backend (gsplat_2dgs_backend.py) agrees:

* Ray-splat intersection, solved directly in camera space (equivalent to the paper's
  homography h_x, h_y / gsplat's ``ray_transforms``): pixel (x, y) has the ray
  r = K^-1 (x, y, 1) (r_z = 1); it meets the disk plane at X = t r, t = (n.p) / (n.r), and
  u = t_u.(X - p) / s_u, v = t_v.(X - p) / s_v.  Written relative to the centre's ray
  r_c = p / p_z (delta = r - r_c has delta_z = 0), the per-pixel work is
  u = e0.delta / (n.r), v = e1.delta / (n.r), n.r = n.r_c + n.delta, with per-disk
  e0 = (t_v x p) / s_u, e1 = (p x t_u) / s_v -- no large cancelling terms, so float32 holds.
* Object-space low-pass (paper Eq. 11): s3 = u^2 + v^2, s2 = 2 |(x, y) - c|^2
  (sigma = sqrt(2)/2 px), c = ``means2d`` = the projected centre K p / p_z;
  G^ = exp(-min(s3, s2) / 2).  The 3D kernel wins ties (2DGS: ``rho3d <= rho2d``); a ray
  parallel to the plane (n.r = 0) has s3 = inf.  An edge-on disk thus still shows as the
  low-pass blob (sigma 0.71 px) around its projected centre.
* Per-fragment depth ("surface" mode, default, as in the 2DGS CUDA code): the intersection
  depth z3 = t where the 3D kernel is used, the centre depth p_z where the low-pass wins
  (there the ray may meet the plane far from the disk).  "center" mode uses p_z everywhere,
  which is what gsplat 1.5.3 renders (its depth is the centre depth fed as a colour channel).
* Pixel (x, y) gets disk i iff min(s3, s2) <= 9 (3-sigma, for either kernel),
  alpha = min(0.999, o G^) >= 1/255 (0.999: gsplat 1.5.3's clamp; the 2DGS code uses 0.99)
  and the surface depth >= near (2DGS: drops intersections behind the near plane, whatever the
  depth mode, so both modes blend the same fragments).  Front to back in centre-depth order
  (ties by index), stopping before the disk that would drop transmittance to <= 1e-4.
* Visible (``Projection.ids``): near < p_z < far and the footprint box -- the exact pixel
  bounding box of the projected 3-sigma disk (its dual conic), united with the low-pass
  circle |(x, y) - c| <= 3/sqrt(2) -- intersects the image.  A disk whose 3-sigma extent
  reaches z <= 0 projects unbounded and gets the whole image as its box.

Outputs (``RenderOutput2D``): channels, alpha, expected depth sum(w z) / max(alpha, 1e-10),
normals = sum(w n_i) in the *camera frame* (psplat's one frame for normals, types.RenderOutput)
with n_i flipped to face the camera (gsplat's rule: keep n iff -n.p_cam > 0) -- not
normalised, so a half-covered pixel has |n| ~ alpha --
and the depth distortion L_d = sum_{i,j} w_i w_j |z_i - z_j| over both orders of each pair
(= 2 sum_{i<j}; gsplat's L1 distortion) on the same per-fragment *metric* camera-space depth
z as ``depth`` (not the paper's NDC-mapped depth: metric depth needs no near/far choice, and
it matches gsplat).  Fragments are composited by centre depth but z is the intersection
depth, so the O(K) prefix-sum form is evaluated in each pixel's own z order (one no-grad sort
per Projection), which makes it the exact double sum.

Gradients: everything is differentiable by autograd w.r.t. means, quats, scales, opacities,
channels and background.  The per-pixel work has a hand-written backward (gradcheck'ed in
float64 and checked against the autograd path, ``analytic_backward=False``).  The per-disk
raster parameters are built from ``means2d`` and the centre depth (p = p_z K^-1 (means2d, 1)),
so ``means2d.grad`` is the full screen-space gradient of the centre at fixed depth -- the
quantity gsplat exposes as ``gradient_2dgs`` for densification -- plus the low-pass term.

Design for 2 CPU cores, as in torch_3dgs.py: the (pixel, disk) fragments are enumerated once per
Projection without grad (each disk's exact footprint box tested densely -- every kernel term
is affine in the pixel offset, so that test is a few broadcast ops -- then the exact
per-pixel rule on the survivors), sorted by (pixel, depth rank) and cut at saturation;
rendering is then 1-D ops over fragments plus a sparse CSR matmul
W[pixels, M] @ [channels | normals | 1], with a hand-written backward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from psplat.core.cameras import Camera
from psplat.core.rotations import quat_to_rotmat
from psplat.rasterizers.fragments import PixelBoxes, build_fragment_list
from psplat.rasterizers.sparse_ops import (
    BlendPattern,
    Fragments,
    argsort_int,
    blend_pattern,
    exclusive,
    exclusive_suffix,
    padded_cumsum,
    pixel_chunks,
    positive_float_order,
    segment_sums,
)
from psplat.rasterizers.types import Projection, RenderOutput, check_render_inputs

ALPHA_MIN = 1.0 / 255.0  # gsplat ALPHA_THRESHOLD
ALPHA_MAX = 0.999  # gsplat 1.5.3's clamp in the 2DGS kernel
SIGMA2_MAX = 9.0  # 3-sigma footprint, for the disk kernel and the low-pass alike
LOWPASS_INV_VAR = 2.0  # s2 = 2 |d|^2: low-pass sigma = sqrt(2)/2 px (gsplat FILTER_INV_SQUARE)
BOX_SLACK = 0.05  # px added to the exact footprint bounds: covers float rounding only
_TINY = 1e-30  # |n.r| floor: a ray parallel to the plane gets s3 = huge, never NaN
_CACHE_KEY = "torch_2dgs"
DEPTH_MODES = ("surface", "center")

# Columns of Projection2D.raster_params (rows of its transpose, which the kernels gather).
_E0X, _E0Y, _E1X, _E1Y, _NX, _NY, _NRC, _MX, _MY, _OP, _Z = range(11)


@dataclass
class Projection2D(Projection):
    """Projection plus the differentiable per-disk data the 2DGS compositor needs (no conic:
    a 2DGS footprint is not an ellipse conic in general, perspective); ``radii`` bound the
    footprint box."""

    # [M, 11]: e0.x, e0.y, e1.x, e1.y, n.x, n.y, n.r_c, means2d x, y, opacity, centre depth
    # (camera frame; see the module docstring), differentiable.
    raster_params: Tensor = field(kw_only=True)
    normals: Tensor = field(kw_only=True)  # [M, 3] camera-frame disk normals facing the camera


@dataclass
class RenderOutput2D(RenderOutput):
    normals: Tensor  # [H, W, 3] sum(w_i n_i), camera frame, n_i facing the camera
    distortion: Tensor  # [H, W] sum_{i,j} w_i w_j |z_i - z_j| (metric camera-space depth)


# ----------------------------------------------------------------------------- projection

def _pixel_to_ray(K: Tensor) -> tuple[float, float, float]:
    """K [3, 3] upper triangular (last row 0 0 1) -> (A00, A01, A11) of the linear part of
    K^-1, so that a pixel offset (dx, dy) changes the ray by (A00 dx + A01 dy, A11 dy, 0)."""
    fx, skew, fy = float(K[0, 0]), float(K[0, 1]), float(K[1, 1])
    return 1.0 / fx, -skew / (fx * fy), 1.0 / fy


@torch.no_grad()
def footprint_bounds(p: Tensor, axis_u: Tensor, axis_v: Tensor, centre2d: Tensor, K: Tensor,
                     rho2: Tensor | float) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Continuous pixel box of {u^2 + v^2 <= rho2} united with the low-pass disk
    {s2 <= rho2}, i.e. every point where min(s3, s2) <= rho2.

    p [N, 3] camera-space centres, axis_u / axis_v [N, 3] = s_u t_u / s_v t_v (camera frame),
    centre2d [N, 2] projected centres, K [3, 3], rho2 [N] or scalar.  Returns x_lo, x_hi,
    y_lo, y_hi [N] (float64; +-inf where the disk reaches z <= 0 and projects unbounded).

    The projected disk boundary is the conic with dual C* = K (rho2 (a a^T + b b^T) - p p^T) K^T
    (a, b the scaled axes); its vertical tangents x = (C*02 +- sqrt(C*02^2 - C*00 C*22)) / C*22
    are the exact x-extent, an ellipse iff C*22 < 0 (the whole disk at z > 0).
    """
    f64 = torch.float64
    Kd = K.to(f64)
    ka, kb, kp = (t.to(f64) @ Kd.T for t in (axis_u, axis_v, p))
    rho2 = torch.as_tensor(rho2, dtype=f64, device=p.device)

    def entry(i: int, j: int) -> Tensor:
        return rho2 * (ka[:, i] * ka[:, j] + kb[:, i] * kb[:, j]) - kp[:, i] * kp[:, j]

    c22 = entry(2, 2)
    bounded = c22 < 0
    safe22 = torch.where(bounded, c22, -torch.ones_like(c22))
    lo_hi = []
    for i in range(2):
        ci2, cii = entry(i, 2), entry(i, i)
        root = torch.sqrt((ci2 * ci2 - cii * safe22).clamp_min(0))
        ends = torch.stack([(ci2 + root) / safe22, (ci2 - root) / safe22])
        lo = torch.where(bounded, ends.amin(0), torch.full_like(c22, -math.inf))
        hi = torch.where(bounded, ends.amax(0), torch.full_like(c22, math.inf))
        # the low-pass disk: 2 |d|^2 <= rho2
        half = torch.sqrt(rho2.clamp_min(0) / LOWPASS_INV_VAR)
        c = centre2d[:, i].to(f64)
        lo_hi += [torch.minimum(lo, c - half), torch.maximum(hi, c + half)]
    return tuple(lo_hi)


def _camera_frame(means: Tensor, quats: Tensor, scales: Tensor,
                  camera: Camera) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """-> p [N, 3] camera-space centres, axes [N, 3, 3] camera-frame (t_u, t_v, n) columns,
    world-frame rotations [N, 3, 3], scales [N, 2]."""
    viewmat = camera.viewmat.to(means)
    rot_w2c, trans = viewmat[:3, :3], viewmat[:3, 3]
    rot = quat_to_rotmat(quats)
    return means @ rot_w2c.T + trans, rot_w2c @ rot, rot, scales[:, :2]


@torch.no_grad()
def visible_and_radii(means: Tensor, quats: Tensor, scales: Tensor,
                      camera: Camera) -> tuple[Tensor, Tensor, tuple[Tensor, Tensor, Tensor]]:
    """-> visible bool [N], radii int32 [N, 2] (pixel half extents about the projected
    centre covering the 3-sigma footprint box; 0 where invisible), and the camera-frame
    (p, s_u t_u, s_v t_v) [N, 3] each, which the fragment builder reuses for its boxes."""
    p, axes, _, s = _camera_frame(means, quats, scales, camera)
    axis_u, axis_v = axes[..., 0] * s[:, :1], axes[..., 1] * s[:, 1:]
    z = p[:, 2]
    in_range = (z > camera.near) & (z < camera.far)
    K = camera.K.to(p)
    zs = torch.where(in_range, z, torch.ones_like(z))  # culled anyway; no division by ~0
    m = (p @ K.T)[:, :2] / zs[:, None]
    x_lo, x_hi, y_lo, y_hi = footprint_bounds(p, axis_u, axis_v, m, K, SIGMA2_MAX)
    visible = (in_range & (x_hi > 0) & (x_lo < camera.width)
               & (y_hi > 0) & (y_lo < camera.height))
    md = m.to(torch.float64)
    rx = torch.maximum(x_hi - md[:, 0], md[:, 0] - x_lo)
    ry = torch.maximum(y_hi - md[:, 1], md[:, 1] - y_lo)
    radii = torch.ceil(torch.stack([rx, ry], -1).nan_to_num(2.0 ** 30)).clamp(0, 2 ** 30)
    radii = radii.to(torch.int32) * visible[:, None]
    return visible, radii, (p, axis_u, axis_v)


def raster_params(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor,
                  camera: Camera) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Differentiable per-disk data for disks in front of the camera.

    -> means2d [N, 2], depths [N], raster params [N, 11] (see ``Projection2D``),
    camera-frame normals facing the camera [N, 3].
    """
    p, axes, _, s = _camera_frame(means, quats, scales, camera)
    K = camera.K.to(p)
    z = p[:, 2]
    means2d = (p @ K.T)[:, :2] / z[:, None]
    # Rebuild the centre from (means2d, z): same value, but now every screen-space effect of
    # moving the centre flows through means2d, so its gradient is the densification signal.
    ray_c = torch.cat([means2d, torch.ones_like(z)[:, None]], -1) @ torch.linalg.inv(K).T
    p_rec = z[:, None] * ray_c
    t_u, t_v, n = axes[..., 0], axes[..., 1], axes[..., 2]
    e0 = torch.linalg.cross(t_v, p_rec) / s[:, :1]
    e1 = torch.linalg.cross(p_rec, t_u) / s[:, 1:]
    n_rc = (n * ray_c).sum(-1)
    params = torch.stack([e0[:, 0], e0[:, 1], e1[:, 0], e1[:, 1], n[:, 0], n[:, 1], n_rc,
                          means2d[:, 0], means2d[:, 1], opacities, z], dim=-1)
    # gsplat's "dual visible" rule: flip n to face the camera (n.p < 0 <=> n_rc < 0).
    with torch.no_grad():
        sign = torch.where(n_rc < 0, 1.0, -1.0).to(p)
    normals = n * sign[:, None]
    return means2d, z, params, normals


# ------------------------------------------------------------------------- per fragment

@dataclass(frozen=True)
class _FragmentEval:
    """Per-fragment values [F] of the 2DGS kernel (see _evaluate)."""

    alpha: Tensor
    gauss: Tensor  # G^ = exp(-s / 2)
    s: Tensor  # min(s3, s2)
    lowpass: Tensor  # bool: the low-pass kernel won
    depth: Tensor  # per-fragment depth of the depth mode
    surface_depth: Tensor  # intersection depth (centre depth where the low-pass won)
    u: Tensor
    v: Tensor
    inv: Tensor  # 1 / (n.r) (when rendering: 1 where the low-pass won)
    q0: Tensor  # e0.delta
    q1: Tensor  # e1.delta
    rx: Tensor  # delta.x
    ry: Tensor  # delta.y
    dx: Tensor  # pixel centre x - means2d x
    dy: Tensor


def _evaluate(g: Tensor, px: Tensor, py: Tensor, ray_map: tuple[float, float, float],
              lowpass: Tensor | None, center_depth: bool) -> _FragmentEval:
    """g [11, F] gathered raster params, px / py [F] pixel centres -> _FragmentEval.

    lowpass None decides the kernel branch (builder); otherwise the builder's decision is
    reused so a branch can never flip between building and rendering.  Differentiable (the
    autograd path); the branch not taken stays finite (n.r := 1 there) so its zero gradient
    never meets an inf.
    """
    e0x, e0y, e1x, e1y, nx, ny, nrc, mx, my, o, zc = g.unbind(0)
    a00, a01, a11 = ray_map
    dx, dy = px - mx, py - my
    rx, ry = a00 * dx + a01 * dy, a11 * dy
    q0 = e0x * rx + e0y * ry
    q1 = e1x * rx + e1y * ry
    nr = nrc + nx * rx + ny * ry
    parallel = nr.abs() < _TINY  # ray parallel to (or inside) the plane: s3 := inf
    nr = torch.where(parallel, _TINY, nr)
    s2 = LOWPASS_INV_VAR * (dx * dx + dy * dy)
    if lowpass is None:
        inv = 1.0 / nr
        u, v = q0 * inv, q1 * inv
        s3 = u * u + v * v
        lowpass = (s2 < s3) | parallel
    else:
        inv = 1.0 / torch.where(lowpass, 1.0, nr)
        u, v = q0 * inv, q1 * inv
        s3 = u * u + v * v
    s = torch.where(lowpass, s2, s3)
    gauss = torch.exp(-0.5 * s)
    alpha = (o * gauss).clamp(max=ALPHA_MAX)
    surface = torch.where(lowpass, zc, zc * nrc * inv)
    return _FragmentEval(alpha, gauss, s, lowpass, zc if center_depth else surface, surface,
                         u, v, inv, q0, q1, rx, ry, dx, dy)


# --------------------------------------------------------------------------- fragments

@dataclass(frozen=True)
class _Chunk:
    """Contributing fragments of the pixel range [p0, p1), grouped by pixel, each pixel's
    fragments in compositing (centre depth) order."""

    p0: int
    p1: int
    gid: Tensor  # [F] index into the M visible disks
    px: Tensor  # [F] pixel-centre x
    py: Tensor  # [F] pixel-centre y
    lowpass: Tensor  # [F] bool: kernel branch decided by the builder
    row: Tensor  # [F] chunk-local pixel
    start: Tensor  # [F] chunk-local index of the first fragment of the same pixel
    end: Tensor  # [F] one past the last fragment of the same pixel
    crow: Tensor  # [rows + 1] chunk-local row pointers
    zperm: Tensor | None  # [F] each pixel's fragments in ascending depth (None: identity)
    pattern: BlendPattern


def _pixel_boxes(proj: "Projection2D", width: int, height: int) -> tuple[PixelBoxes, Tensor]:
    """-> the candidate pixel boxes per disk, and the (slightly loosened) bound on
    s = min(s3, s2) a pixel must meet [M] (float64).

    Opacity-aware: o exp(-s/2) >= 1/255 needs s <= 2 ln(255 o), so the box bounds the
    footprint at rho2 = min(9, 2 ln(255 o)), plus BOX_SLACK (the bounds are exact; the exact
    per-pixel rule is applied to the survivors afterwards).
    """
    prm = proj.raster_params.detach()
    K = proj.camera.K.to(prm)
    p, axis_u, axis_v = proj.cache[(_CACHE_KEY, "frame")]  # stored by project()
    o = prm[:, _OP].to(torch.float64)
    rho2 = torch.clamp(2.0 * torch.log(o.clamp_min(1e-300) / ALPHA_MIN), max=SIGMA2_MAX)
    live = rho2 > 0
    rho2 = rho2.clamp_min(0)
    x_lo, x_hi, y_lo, y_hi = footprint_bounds(p, axis_u, axis_v, prm[:, _MX:_MY + 1], K, rho2)

    def pixel_range(lo: Tensor, hi: Tensor, size: int) -> tuple[Tensor, Tensor]:
        # pixel i (centre i + 0.5) is a candidate iff lo - slack <= i + 0.5 <= hi + slack
        first = torch.ceil(lo.clamp(-2.0, size + 2.0) - 0.5 - BOX_SLACK).long().clamp(0, size)
        last = torch.floor(hi.clamp(-2.0, size + 2.0) - 0.5 + BOX_SLACK).long().clamp(-1, size - 1)
        return first, (last - first + 1).clamp_min(0) * live

    x0, bw = pixel_range(x_lo, x_hi, width)
    y0, bh = pixel_range(y_lo, y_hi, height)
    return PixelBoxes(x0, y0, bw, bh), rho2 * (1.0 + 1e-4) + 1e-4


def _box_test(prm_t: Tensor, boxes: PixelBoxes, limit: Tensor,
              ray_map: tuple[float, float, float]):
    """-> fragments.BoxTest of the disks: min(s3, s2) <= limit on each box, padded to s x s.

    Every kernel term is affine in the pixel offset, so q0, q1, n.r and s2 are sums of a
    per-column and a per-row part: one broadcast op each on [G, s, s].
    """
    a00, a01, a11 = ray_map

    def test(sel: Tensor, s: int) -> Tensor:
        e0x, e0y, e1x, e1y, nx, ny, nrc, mx, my = prm_t.index_select(1, sel)[:9]
        x0, y0, bw, bh = (t.index_select(0, sel) for t in (boxes.x0, boxes.y0, boxes.bw,
                                                              boxes.bh))
        step = torch.arange(s, device=prm_t.device)
        dx = (x0[:, None] + step).to(prm_t.dtype) + (0.5 - mx[:, None])  # [G, s]
        dy = (y0[:, None] + step).to(prm_t.dtype) + (0.5 - my[:, None])  # [G, s]
        # padding outside a disk's own box -> NaN, which every comparison below rejects
        dx = dx.masked_fill(step >= bw[:, None], math.nan)
        dy = dy.masked_fill(step >= bh[:, None], math.nan)

        def affine(cx: Tensor, cy: Tensor, c0: Tensor | None = None) -> Tensor:
            col = (cx * a00)[:, None] * dx
            row = (cx * a01 + cy * a11)[:, None] * dy
            if c0 is not None:
                row = row + c0[:, None]
            return col[:, None, :] + row[:, :, None]  # [G, s(y), s(x)]

        q0, q1 = affine(e0x, e0y), affine(e1x, e1y)
        nr = affine(nx, ny, nrc)
        lim = limit.index_select(0, sel).to(prm_t.dtype)[:, None, None]
        # s3 = (q0^2 + q1^2) / nr^2 <= lim without a division (n.r = 0 only keeps
        # q0 = q1 = 0: a superset is fine here)
        disk = (q0 * q0 + q1 * q1) <= lim * (nr * nr)
        s2 = LOWPASS_INV_VAR * ((dx * dx)[:, None, :] + (dy * dy)[:, :, None])
        return disk | (s2 <= lim)

    return test


def _exact_rule(prm_t: Tensor, ray_map, near: float, center_depth: bool):
    """-> fragments.ExactRule of 2DGS: min(s3, s2) <= 9, alpha >= 1/255, surface depth >=
    near, with the renderer's arithmetic (_evaluate decides the kernel branch here; the
    renderer reuses the decision).  Extras: the branch (lowpass) and the fragment depth."""

    def exact(gid: Tensor, px: Tensor, py: Tensor):
        ev = _evaluate(prm_t.index_select(1, gid), px, py, ray_map, None, center_depth)
        valid = ((ev.s <= SIGMA2_MAX) & (ev.alpha >= ALPHA_MIN)
                 & (ev.surface_depth >= near) & torch.isfinite(ev.surface_depth))
        return valid, ev.alpha, (ev.lowpass, ev.depth)

    return exact


@torch.no_grad()
def build_fragments(proj: "Projection2D", chunk_size: int, center_depth: bool) -> Fragments:
    """Discrete part of rendering, once per Projection (no grad): the shared builder
    (fragments.py) with the 2DGS box test and rule, then pixel chunks, each pixel's
    fragments also in ascending fragment depth for the distortion term."""
    cam = proj.camera
    prm_t = proj.raster_params.detach().T.contiguous()  # [11, M]
    ray_map = _pixel_to_ray(cam.K)
    boxes, limit = _pixel_boxes(proj, cam.width, cam.height)
    fl = build_fragment_list(proj.depths.detach(), boxes, _box_test(prm_t, boxes, limit, ray_map),
                             _exact_rule(prm_t, ray_map, cam.near, center_depth), cam.width,
                             cam.height, chunk_size, prm_t.dtype)
    lowpass, depth = fl.extras
    chunks = []
    for pc in pixel_chunks(fl.crow, fl.pixel, chunk_size):
        f0, f1 = pc.f0, pc.f1
        zperm = None
        if not center_depth:
            # each pixel's fragments in ascending depth: stable sort by depth, then by pixel
            by_depth = positive_float_order(depth[f0:f1])
            zperm = by_depth.index_select(0, argsort_int(pc.row.index_select(0, by_depth)))
        chunks.append(_Chunk(
            pc.p0, pc.p1, fl.gid[f0:f1], fl.px[f0:f1], fl.py[f0:f1], lowpass[f0:f1], pc.row,
            start=pc.start, end=pc.end, crow=pc.crow, zperm=zperm,
            pattern=blend_pattern(pc.crow, pc.row, fl.gid[f0:f1], int(prm_t.shape[1]))))
    chunks = tuple(chunks)
    return Fragments(fl.crow, fl.gid, lambda: chunks)


# ---------------------------------------------------------------------------- blending

def _distortion_terms(w: Tensor, z: Tensor,
                      chunk: _Chunk) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:
    """w, z [F] (compositing order) -> (ws, zs, a_ex, b_ex, a_row, b_row): w and z in each
    pixel's ascending-z order, the exclusive in-pixel prefix sums A = sum w, B = sum w z
    in that order [F], and the pixel totals [rows].  The prefix sums are float64 differences
    of one global sum, cast back to w's dtype once they are small."""
    if chunk.zperm is not None:
        w, z = w.index_select(0, chunk.zperm), z.index_select(0, chunk.zperm)
    # the permutation keeps every pixel's fragments contiguous, so start/row still apply
    cs_a, cs_b = padded_cumsum(w), padded_cumsum(w * z)
    return (w, z, exclusive(cs_a, chunk.start).to(w.dtype),
            exclusive(cs_b, chunk.start).to(w.dtype), segment_sums(cs_a, chunk.crow),
            segment_sums(cs_b, chunk.crow))


def _unpermute(x: Tensor, chunk: _Chunk) -> Tensor:
    """Values [F] in z order -> compositing order."""
    if chunk.zperm is None:
        return x
    out = torch.empty_like(x)
    out[chunk.zperm] = x
    return out


def _chunk_forward(prm_t: Tensor, chunk: _Chunk, ray_map, center_depth: bool):
    g = prm_t.index_select(1, chunk.gid)
    ev = _evaluate(g, chunk.px, chunk.py, ray_map, chunk.lowpass, center_depth)
    cs = padded_cumsum(torch.log1p(-ev.alpha))
    trans = torch.exp(exclusive(cs, chunk.start)).to(ev.alpha.dtype)
    return g, ev, trans, ev.alpha * trans


class _Composite(torch.autograd.Function):
    """(out [rows, C'], geo [rows, 2]) for one pixel chunk: out = W @ feats with
    W[p, i] = w_pi = alpha_pi T_pi; geo = (sum_i w_i z_i, sum_ij w_i w_j |z_i - z_j|).

    Hand-written backward: dL/dw per fragment (sampled dense product for the matmul part,
    closed forms for depth and distortion), dL/dalpha by suffix sums, then the chain through
    the 2DGS kernel to the 11 raster parameters, scattered with a CSR matmul.
    """

    @staticmethod
    def forward(ctx, prm_t: Tensor, feats: Tensor, chunk: _Chunk, ray_map, center_depth: bool):
        _, ev, trans, w = _chunk_forward(prm_t, chunk, ray_map, center_depth)
        out = chunk.pattern.matrix(w.to(feats.dtype)) @ feats
        depth_num = segment_sums(padded_cumsum(w * ev.depth), chunk.crow)
        dist = _distortion_terms(w, ev.depth, chunk)
        ws, zs, a_ex, b_ex, _, _ = dist
        distortion = segment_sums(padded_cumsum(2.0 * ws * (zs * a_ex - b_ex)), chunk.crow)
        # prm_t, not the [11, F] gather g: re-gathering in backward is cheap, 44 B/fragment is not
        ctx.save_for_backward(feats, prm_t, trans, w, ev.alpha, ev.gauss, ev.depth, ev.u, ev.v,
                              ev.inv, ev.q0, ev.q1, ev.rx, ev.ry, ev.dx, ev.dy, *dist)
        ctx.chunk, ctx.ray_map, ctx.center_depth = chunk, ray_map, center_depth
        geo = torch.stack([depth_num, distortion], -1).to(prm_t.dtype)
        return out, geo

    @staticmethod
    def backward(ctx, grad_out: Tensor, grad_geo: Tensor):
        (feats, prm_t, trans, w, alpha, gauss, z, u, v, inv, q0, q1, rx, ry, dx, dy, ws, zs,
         a_ex, b_ex, a_row, b_row) = ctx.saved_tensors
        chunk: _Chunk = ctx.chunk
        grad_out = grad_out.contiguous()
        grad_prm = grad_feats = None
        if ctx.needs_input_grad[1]:
            grad_feats = chunk.pattern.transposed(w.to(feats.dtype)) @ grad_out
        if not ctx.needs_input_grad[0]:
            return grad_prm, grad_feats, None, None, None
        dtype = w.dtype
        g_depth = grad_geo[:, 0].to(dtype).index_select(0, chunk.row)
        g_dist = grad_geo[:, 1].to(dtype).index_select(0, chunk.row)
        grad_w = torch.sparse.sampled_addmm(chunk.pattern.matrix(w.to(feats.dtype)), grad_out,
                                            feats.T, beta=0.0).values().to(dtype)
        grad_w = grad_w + g_depth * z
        grad_z = g_depth * w
        # distortion: dL/dw_k = 2 sum_j w_j |z_k - z_j| = 2 (z_k (2A_k - A) - (2B_k - B)),
        # dL/dz_k = 2 w_k sum_j w_j sign(z_k - z_j) = 2 w_k (2A_k + w_k - A), A_k / B_k the
        # in-pixel exclusive prefix sums in ascending z, A / B the pixel totals (the z order
        # only permutes within pixels, so chunk.row also gives each z-ordered fragment's pixel)
        a_tot = a_row.to(dtype).index_select(0, chunk.row)
        b_tot = b_row.to(dtype).index_select(0, chunk.row)
        dl_dw = 2.0 * (zs * (2.0 * a_ex - a_tot) - (2.0 * b_ex - b_tot))
        dl_dz = 2.0 * ws * (2.0 * a_ex + ws - a_tot)
        grad_w = grad_w + g_dist * _unpermute(dl_dw, chunk)
        grad_z = grad_z + g_dist * _unpermute(dl_dz, chunk)
        # through w_f = alpha_f prod_{j<f} (1 - alpha_j)
        cs = padded_cumsum(w * grad_w)
        behind = exclusive_suffix(cs, chunk.end).to(dtype)
        grad_alpha = trans * grad_w - behind / (1.0 - alpha)
        g = prm_t.index_select(1, chunk.gid)
        grad_prm = _kernel_backward(grad_alpha, grad_z, g, chunk.lowpass, gauss, alpha, u, v,
                                    inv, q0, q1, rx, ry, dx, dy, ctx.ray_map,
                                    ctx.center_depth)
        grad_prm = chunk.pattern.scatter_matrix(dtype) @ grad_prm  # [M, 11]
        return grad_prm.T, grad_feats, None, None, None


def _kernel_backward(grad_alpha: Tensor, grad_z: Tensor, g: Tensor, lowpass: Tensor,
                     gauss: Tensor, alpha: Tensor, u: Tensor, v: Tensor, inv: Tensor,
                     q0: Tensor, q1: Tensor, rx: Tensor, ry: Tensor, dx: Tensor, dy: Tensor,
                     ray_map, center_depth: bool) -> Tensor:
    """dL/dalpha, dL/dz [F] -> dL/d(raster params) per fragment [F, 11] (see _evaluate)."""
    e0x, e0y, e1x, e1y, nx, ny, nrc, _, _, o, zc = g.unbind(0)
    g_a = torch.where(o * gauss < ALPHA_MAX, grad_alpha, 0.0)  # clamp: no gradient
    g_o = g_a * gauss
    g_s = -0.5 * g_a * alpha  # d alpha / d s = -alpha / 2 where unclamped
    disk = ~lowpass
    g_s3 = torch.where(disk, g_s, 0.0)
    g_s2 = torch.where(lowpass, g_s, 0.0)
    g_u, g_v = 2.0 * u * g_s3, 2.0 * v * g_s3
    g_inv = g_u * q0 + g_v * q1
    g_nrc: Tensor | float = 0.0
    if center_depth:
        g_zc = grad_z
    else:  # z = zc on the low-pass branch, zc * nrc * inv on the disk branch
        g_z3 = torch.where(disk, grad_z, 0.0)
        g_zc = torch.where(lowpass, grad_z, 0.0) + g_z3 * nrc * inv
        g_nrc = g_z3 * zc * inv
        g_inv = g_inv + g_z3 * zc * nrc
    g_q0, g_q1 = g_u * inv, g_v * inv
    g_nr = torch.where(disk, -(g_inv * inv) * inv, 0.0)  # inv = 1 on the low-pass branch
    g_rx = g_q0 * e0x + g_q1 * e1x + g_nr * nx
    g_ry = g_q0 * e0y + g_q1 * e1y + g_nr * ny
    a00, a01, a11 = ray_map
    lp = 2.0 * LOWPASS_INV_VAR * g_s2  # d s2 / d dx = 4 dx
    g_dx = a00 * g_rx + lp * dx
    g_dy = a01 * g_rx + a11 * g_ry + lp * dy
    return torch.stack([g_q0 * rx, g_q0 * ry, g_q1 * rx, g_q1 * ry, g_nr * rx, g_nr * ry,
                        g_nrc + g_nr, -g_dx, -g_dy, g_o, g_zc], dim=1)


def _composite_autograd(prm_t: Tensor, feats: Tensor, chunk: _Chunk, ray_map,
                        center_depth: bool) -> tuple[Tensor, Tensor]:
    """The same as _Composite with autograd doing the backward (cross-check path)."""
    _, ev, _, w = _chunk_forward(prm_t, chunk, ray_map, center_depth)
    rows = chunk.p1 - chunk.p0
    contrib = w.to(feats.dtype)[:, None] * feats.index_select(0, chunk.gid)
    out = feats.new_zeros(rows, feats.shape[1]).index_add(0, chunk.row, contrib)
    ws, zs, a_ex, b_ex, _, _ = _distortion_terms(w, ev.depth, chunk)
    per_frag = torch.stack([(w * ev.depth).double(),
                            _unpermute(2.0 * ws * (zs * a_ex - b_ex), chunk)], -1)
    geo = per_frag.new_zeros(rows, 2).index_add(0, chunk.row, per_frag)
    return out, geo.to(prm_t.dtype)


def composite(proj: "Projection2D", frags: Fragments, channels: Tensor,
              background: Tensor | None, center_depth: bool,
              analytic_backward: bool = True) -> RenderOutput2D:
    """channels [M, C] -> RenderOutput2D ([H, W, C], [H, W] x 2, [H, W, 3], [H, W])."""
    cam = proj.camera
    n_ch = channels.shape[-1]
    prm_t = proj.raster_params.T.contiguous()  # [11, M]: per-fragment gathers along dim 1
    ray_map = _pixel_to_ray(cam.K)
    # normals and alpha ride along as four extra columns of the blend matmul
    feats = torch.cat([channels, proj.normals.to(channels), torch.ones_like(channels[:, :1])],
                      dim=-1)
    outs, geos = [], []
    for chunk in frags.chunks:
        if analytic_backward:
            out, geo = _Composite.apply(prm_t, feats, chunk, ray_map, center_depth)
        else:
            out, geo = _composite_autograd(prm_t, feats, chunk, ray_map, center_depth)
        outs.append(out)
        geos.append(geo)
    h, w = cam.height, cam.width
    out = torch.cat(outs, 0).reshape(h, w, n_ch + 4)
    geo = torch.cat(geos, 0).reshape(h, w, 2)
    color, normals, alpha = out[..., :n_ch], out[..., n_ch:n_ch + 3], out[..., n_ch + 3]
    if background is not None:
        color = color + (1.0 - alpha)[..., None] * background.to(color)
    return RenderOutput2D(channels=color, depth=geo[..., 0] / alpha.clamp_min(1e-10).to(geo),
                          alpha=alpha, normals=normals, distortion=geo[..., 1])


# ----------------------------------------------------------------------- geometry helpers

def normals_to_world(normals: Tensor, camera: Camera) -> Tensor:
    """Camera-frame normals [..., 3] (e.g. RenderOutput2D.normals) -> world frame [..., 3]
    (n_world = R_c2w n_cam = R_w2c^T n_cam, as rows n_cam @ R_w2c)."""
    return normals @ camera.viewmat[:3, :3].to(normals)


# ----------------------------------------------------------------------------- rasterizer

class Torch2DGSRasterizer:
    """CPU/any-device 2DGS rasterizer differentiable by autograd (see the module docstring).

    depth_mode "surface" (default): per-fragment ray-splat intersection depth (2DGS);
    "center": the disk centre's depth (gsplat 1.5.3's behaviour, for parity).
    chunk_size bounds the candidate pixels / fragments processed at once; it never changes
    the result beyond float rounding.  analytic_backward=False lets autograd differentiate
    the per-fragment work (slower; a cross-check).  2DGS has no compiled (numba) kernel yet.
    """

    primitives = frozenset({"2dgs"})

    def __init__(self, chunk_size: int = 1 << 21, depth_mode: str = "surface",
                 analytic_backward: bool = True):
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        if depth_mode not in DEPTH_MODES:
            raise ValueError(f"depth_mode must be one of {DEPTH_MODES}, got {depth_mode!r}")
        self.chunk_size = int(chunk_size)
        self.depth_mode = depth_mode
        self.analytic_backward = bool(analytic_backward)

    def project(self, means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor,
                camera: Camera) -> Projection2D:
        """means [N, 3], quats [N, 4] wxyz, scales [N, 3] (only [:, :2] used), opacities [N]
        -> Projection2D of the M visible disks."""
        visible, radii, frame = visible_and_radii(means.detach(), quats.detach(),
                                                  scales.detach(), camera)
        ids = torch.nonzero(visible).squeeze(1)
        means2d, depths, params, normals = raster_params(
            means[ids], quats[ids], scales[ids], opacities[ids], camera)
        proj = Projection2D(
            ids=ids, means2d=means2d, depths=depths, radii=radii[ids], opacities=opacities[ids],
            camera=camera,
            raster_params=params, normals=normals)
        proj.cache[(_CACHE_KEY, "frame")] = tuple(t[ids] for t in frame)
        return proj

    def fragments(self, proj: Projection2D) -> Fragments:
        """Cached per Projection (keyed by chunk_size and depth mode, which shape them)."""
        key = (_CACHE_KEY, self.chunk_size, self.depth_mode)
        if key not in proj.cache:
            proj.cache[key] = build_fragments(proj, self.chunk_size,
                                              self.depth_mode == "center")
        return proj.cache[key]

    def render(self, proj: Projection2D, channels: Tensor,
               background: Tensor | None = None) -> RenderOutput2D:
        """channels [M, C] aligned with proj.ids, background [C] or None -> RenderOutput2D."""
        check_render_inputs(proj, channels, type(self).__name__, Projection2D)
        return composite(proj, self.fragments(proj), channels, background,
                         self.depth_mode == "center", self.analytic_backward)
