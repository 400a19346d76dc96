"""Pure-torch 3D Gaussian splatting (EWA) rasterizer: the CPU reference backend.

Hand-written because no library ships a differentiable CPU rasterizer.  The rules follow
gsplat 1.5.3 (``fully_fused_projection`` + ``rasterize_to_pixels``) so the two backends agree:

* EWA: cov2d = J W R S S^T R^T W^T J^T + eps2d * I, J evaluated at the camera-space mean with
  x/z, y/z clamped to 30% of the half-FoV beyond the image edge (as 3DGS/gsplat do).
* Visible: near < z < far, det(cov2d) > 0, and the 3-sigma box intersects the image.
* Pixel p gets Gaussian i iff d2 = delta^T conic delta <= 9 and
  alpha = min(0.999, o * exp(-d2 / 2)) >= 1/255; front-to-back in depth order, stopping
  *before* the Gaussian that would drop the transmittance to <= 1e-4.

Design for 2 CPU cores: instead of dense [tiles, pixels, gaussians] blocks (mostly zeros:
a 3-sigma ellipse covers ~10% of the 16x16 tiles it touches), the exact contributing
(pixel, Gaussian) *fragments* are enumerated once per Projection without grad (dense per-box
tests, bucketed by box size), radix-sorted on an integer (pixel, depth rank) key, and cut
after each pixel's saturation point.  Rendering is then ~20 1-D ops over fragments for the
blend weights (hand-written backward, shared by every render of the Projection) plus one
sparse CSR matmul ``W[pixels, M] @ channels[M, C]`` per channel set, whose backward uses
MKL's CSR kernels (W^T @ grad and a sampled dense product): the channel count only costs
the matmul and no [fragments, C] tensor is ever built.

That tensor-op path is the reference (``kernel="torch"``; any device).  On the CPU the default
``kernel="auto"`` runs the same steps as compiled loops (numba_ewa.py, docs/performance.md):
the projection with a hand-written backward (_numba_project_kernels.py), the same fragment
list bit for bit, a fused per-pixel blend with a hand-written compiled backward, and for
no-grad renders a single pass straight from the boxes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from psplat.core.cameras import Camera
from psplat.core.rotations import quat_to_rotmat
from psplat.rasterizers import numba_ewa
from psplat.rasterizers.fragments import T_MIN, FragmentList, PixelBoxes, build_fragment_list, from_row_pointers
from psplat.rasterizers.numba_ewa import (
    EWABlend,
    EWAProject,
    ewa_blend,
    ewa_fragment_list,
    ewa_render_direct,
    projection_constants,
)
from psplat.rasterizers.sparse_ops import (
    BlendPattern,
    Fragments,
    PixelChunk,
    blend_pattern,
    depth_ranks,
    exclusive,
    exclusive_suffix,
    padded_cumsum,
    pixel_chunks,
)
from psplat.rasterizers.types import EWAProjection, RenderOutput, check_render_inputs

ALPHA_MIN = 1.0 / 255.0  # gsplat ALPHA_THRESHOLD
ALPHA_MAX = 0.999  # gsplat 1.5.3 clamps alpha to 0.999 (not 3DGS's 0.99)
MAHALANOBIS2_MAX = 9.0  # 3-sigma footprint
FOV_CLAMP = 0.3  # Jacobian clamp: fraction of tan(half-FoV) allowed beyond the image edge
_CACHE_KEY = "torch_3dgs"


# ----------------------------------------------------------------------------- projection

def _camera_covariance(quats: Tensor, scales: Tensor, rot_w2c: Tensor) -> Tensor:
    """quats [N, 4], scales [N, 3], rot_w2c [3, 3] -> camera-space covariance [N, 3, 3]."""
    # (W R S)(W R S)^T == W (R S S^T R^T) W^T, one batched matmul instead of three.
    m = rot_w2c @ quat_to_rotmat(quats) * scales[:, None, :]
    return m @ m.transpose(-1, -2)


def _perspective_jacobian(p_cam: Tensor, camera: Camera) -> Tensor:
    """p_cam [N, 3] camera-space points -> d(pixel)/d(p_cam) [N, 2, 3].

    Evaluated at x/z, y/z clamped a bit beyond the FoV: far off-screen Gaussians would
    otherwise get huge, meaningless footprints (3DGS/gsplat behaviour).
    """
    K = camera.K.to(p_cam)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    w, h = camera.width, camera.height
    lim_x_pos = (w - cx) / fx + FOV_CLAMP * 0.5 * w / fx
    lim_x_neg = cx / fx + FOV_CLAMP * 0.5 * w / fx
    lim_y_pos = (h - cy) / fy + FOV_CLAMP * 0.5 * h / fy
    lim_y_neg = cy / fy + FOV_CLAMP * 0.5 * h / fy
    x, y, z = p_cam.unbind(-1)
    rz = 1.0 / z
    tx = z * torch.minimum(torch.maximum(x * rz, -lim_x_neg), lim_x_pos)
    ty = z * torch.minimum(torch.maximum(y * rz, -lim_y_neg), lim_y_pos)
    zero = torch.zeros_like(z)
    row0 = torch.stack([fx * rz, zero, -fx * tx * rz * rz], dim=-1)
    row1 = torch.stack([zero, fy * rz, -fy * ty * rz * rz], dim=-1)
    return torch.stack([row0, row1], dim=-2)


def ewa_project(means: Tensor, quats: Tensor, scales: Tensor, camera: Camera,
                eps2d: float = 0.3) -> tuple[Tensor, Tensor, Tensor]:
    """-> means2d [N, 2] pixels, cov2d [N, 2, 2] (dilated by eps2d), depths [N]."""
    viewmat = camera.viewmat.to(means)
    rot, trans = viewmat[:3, :3], viewmat[:3, 3]
    p_cam = means @ rot.T + trans
    depths = p_cam[:, 2]
    # Gaussians at or behind the near plane get a dummy z = 1: they are culled anyway, and
    # dividing by z ~ 0 would put inf/NaN into the (masked) backward pass.
    safe = depths > camera.near
    p_cam = torch.where(safe[:, None], p_cam, torch.ones_like(p_cam))
    jac = _perspective_jacobian(p_cam, camera)
    cov2d = jac @ _camera_covariance(quats, scales, rot) @ jac.transpose(-1, -2)
    cov2d = cov2d + eps2d * torch.eye(2, dtype=means.dtype, device=means.device)
    K = camera.K.to(means)
    xy = p_cam[:, :2] / p_cam[:, 2:3]
    means2d = xy * torch.stack([K[0, 0], K[1, 1]]) + torch.stack([K[0, 2], K[1, 2]])
    return means2d, cov2d, depths


def conics_from_cov(cov2d: Tensor) -> tuple[Tensor, Tensor]:
    """cov2d [N, 2, 2] -> conics [N, 3] (a, b, c) of the inverse, det [N]."""
    a, b, c = cov2d[:, 0, 0], cov2d[:, 0, 1], cov2d[:, 1, 1]
    det = a * c - b * b
    inv_det = 1.0 / det
    return torch.stack([c * inv_det, -b * inv_det, a * inv_det], dim=-1), det


def footprint_radii(cov2d: Tensor) -> Tensor:
    """cov2d [N, 2, 2] -> int32 [N, 2]: per-axis 3-sigma half extents in pixels.

    3*sqrt(cov_xx) is exactly the x half-width of the ellipse d2 <= 9, so culling with it is
    conservative w.r.t. the per-pixel rule.
    """
    var = torch.stack([cov2d[:, 0, 0], cov2d[:, 1, 1]], dim=-1).clamp_min(0)
    return torch.ceil(3.0 * var.sqrt()).clamp_max(2 ** 30).to(torch.int32)


def visible_mask(means2d: Tensor, cov2d: Tensor, depths: Tensor, camera: Camera) -> Tensor:
    """-> bool [N]: in the depth range, non-degenerate, 3-sigma box intersecting the image.

    Every comparison is written so that NaN/inf (Gaussians at z ~ 0) read as invisible.
    """
    _, det = conics_from_cov(cov2d)
    r = footprint_radii(cov2d).to(means2d.dtype)
    x, y = means2d.unbind(-1)
    on_image = ((x + r[:, 0] > 0) & (x - r[:, 0] < camera.width)
                & (y + r[:, 1] > 0) & (y - r[:, 1] < camera.height))
    return (depths > camera.near) & (depths < camera.far) & (det > 0) & on_image


# ------------------------------------------------------------------------------ fragments

def _alpha_terms(gathered: Tensor, px: Tensor, py: Tensor) -> tuple[Tensor, ...]:
    """gathered [F, 6] (mean x, mean y, conic a, b, c, opacity), px/py [F] ->
    dx, dy, (u, v) = conic @ (dx, dy), d2, exp(-d2 / 2), alpha, each [F].

    The single definition of the per-pixel arithmetic: the builder's exact threshold test and
    both renderers call it, so the alphas that were tested are the ones that get blended.
    """
    mx, my, a, b, c, o = gathered.unbind(1)  # unbind: a select's backward zero-fills [F, 6]
    dx, dy = mx - px, my - py
    u = a * dx + b * dy
    v = b * dx + c * dy
    d2 = dx * u + dy * v
    gauss = torch.exp(-0.5 * d2)
    return dx, dy, u, v, d2, gauss, (o * gauss).clamp(max=ALPHA_MAX)


def fragment_alpha(params: Tensor, gid: Tensor, px: Tensor,
                   py: Tensor) -> tuple[Tensor, Tensor]:
    """params [M, 6]; gid/px/py [F] -> alpha, d2 [F] (differentiable w.r.t. params)."""
    terms = _alpha_terms(params.index_select(0, gid), px, py)
    return terms[6], terms[4]


def _pack_params(proj: EWAProjection) -> Tensor:
    """-> [M, 6] per-Gaussian raster parameters, gathered once per fragment chunk."""
    return torch.cat([proj.means2d, proj.conics, proj.opacities[:, None]], dim=-1)


def _pixel_boxes(params: Tensor, width: int, height: int) -> tuple[PixelBoxes, Tensor]:
    """params [M, 6] -> the candidate pixel boxes, and lim2 [M]: the d2 beyond which a pixel
    cannot contribute, min(9, 2 ln(255 o)).

    The box bounds the ellipse d2 <= lim2 plus one pixel of slack for rounding.
    """
    a, b, c, o = params[:, 2], params[:, 3], params[:, 4], params[:, 5]
    # o * exp(-d2 / 2) >= 1/255  <=>  d2 <= 2 ln(255 o)
    lim2 = torch.clamp(2.0 * torch.log(o.clamp_min(1e-30) / ALPHA_MIN), max=MAHALANOBIS2_MAX)
    det = (a * c - b * b).clamp_min(1e-30)
    live = lim2 > 0
    lim2 = lim2.clamp_min(0)
    hx = torch.sqrt(lim2 * c / det).clamp_max(4 * (width + height))
    hy = torch.sqrt(lim2 * a / det).clamp_max(4 * (width + height))
    # clamping the centre only to keep the ints small: the box stays a superset on-image
    mx = params[:, 0].clamp(-2 * width, 3 * width)
    my = params[:, 1].clamp(-2 * height, 3 * height)
    x0 = torch.ceil(mx - hx - 0.5).long().sub(1).clamp(0, width)
    x1 = torch.floor(mx + hx - 0.5).long().add(1).clamp(-1, width - 1)
    y0 = torch.ceil(my - hy - 0.5).long().sub(1).clamp(0, height)
    y1 = torch.floor(my + hy - 0.5).long().add(1).clamp(-1, height - 1)
    bw = (x1 - x0 + 1).clamp_min(0) * live
    bh = (y1 - y0 + 1).clamp_min(0) * live
    return PixelBoxes(x0, y0, bw, bh), lim2


def _candidate_limit(lim2: Tensor) -> Tensor:
    """lim2 [M] -> the candidate test's d2 bound [M]: a little slack on the (log-domain)
    alpha limit; d2 <= 9 is exact."""
    return torch.where(lim2 < MAHALANOBIS2_MAX, lim2 + 1e-3, lim2)


def _box_test(params: Tensor, boxes: PixelBoxes, limit: Tensor):
    """-> fragments.BoxTest of the ellipses: d2 <= limit on each box, padded to s x s."""

    def test(sel: Tensor, s: int) -> Tensor:
        g = params.index_select(0, sel)
        x0, y0, bw, bh = (t.index_select(0, sel) for t in (boxes.x0, boxes.y0, boxes.bw,
                                                              boxes.bh))
        step = torch.arange(s, device=params.device)
        dx = g[:, 0:1] - ((x0[:, None] + step).to(params.dtype) + 0.5)  # [G, s] along x
        dy = g[:, 1:2] - ((y0[:, None] + step).to(params.dtype) + 0.5)  # [G, s] along y
        # padding outside a Gaussian's own box -> inf: d2 becomes inf or NaN, both fail "<="
        dx = dx.masked_fill(step >= bw[:, None], math.inf)
        dy = dy.masked_fill(step >= bh[:, None], math.inf)
        d2 = ((g[:, 2:3] * dx * dx)[:, None, :]
              + (2.0 * g[:, 3:4] * dx)[:, None, :] * dy[:, :, None]
              + (g[:, 4:5] * dy * dy)[:, :, None])  # [G, s(y), s(x)]
        return d2 <= limit.index_select(0, sel)[:, None, None]

    return test


def _exact_rule(params: Tensor):
    """-> fragments.ExactRule of 3DGS: d2 <= 9 and alpha >= 1/255, with the renderer's
    arithmetic (fragment_alpha)."""

    def exact(gid: Tensor, px: Tensor, py: Tensor):
        alpha, d2 = fragment_alpha(params, gid, px, py)
        return (d2 <= MAHALANOBIS2_MAX) & (alpha >= ALPHA_MIN), alpha, ()

    return exact


def _log_transmittance(alpha: Tensor, start: Tensor) -> Tensor:
    """alpha [F] grouped by pixel, start [F] -> log T before each fragment [F].

    One global float64 cumsum minus the value at each segment start: the global sum grows
    with the pixel count, so float32 would lose the per-pixel precision.
    """
    # .double() before the cumsum, not padded_cumsum's own upcast: cumsum(dtype=) would run
    # the autograd path's backward (the reverse cumsum) in alpha's dtype
    cs = padded_cumsum(torch.log1p(-alpha).double())
    return exclusive(cs, start).to(alpha.dtype)


@dataclass(frozen=True)
class _Chunk:
    """Fragments of the pixel range [p0, p1): everything one blend call needs."""

    p0: int
    p1: int
    gid: Tensor  # [F] long index into the M visible Gaussians
    px: Tensor  # [F] pixel-centre x
    py: Tensor  # [F] pixel-centre y
    start: Tensor  # [F] chunk-local index of the first fragment of the same pixel
    end: Tensor  # [F] chunk-local index one past the last fragment of the same pixel
    pattern: BlendPattern


@torch.no_grad()
def build_fragments(proj: EWAProjection, chunk_size: int, kernel: str = "torch") -> Fragments:
    """Discrete part of rendering, done once per Projection (no grad).

    kernel "torch": the shared tensor-op builder (fragments.py); "numba": the compiled CPU
    kernel (numba_ewa.py), the same list bit for bit.
    """
    cam = proj.camera
    params = _pack_params(proj).detach()
    boxes, lim2 = _pixel_boxes(params, cam.width, cam.height)
    limit = _candidate_limit(lim2)
    m = int(params.shape[0])

    def chunks_of(frags: FragmentList) -> tuple:
        return tuple(_make_chunk(pc, frags.gid, (frags.px, frags.py), m)
                     for pc in pixel_chunks(frags.crow, frags.pixel, chunk_size))

    if kernel == "numba":
        _, rank_to_id = depth_ranks(proj.depths.detach())
        crow, gid, alpha = ewa_fragment_list(params, rank_to_id, boxes, limit, cam.width,
                                             cam.height, ALPHA_MIN, ALPHA_MAX,
                                             MAHALANOBIS2_MAX, T_MIN)
        crow, gid = crow.to(params.device), gid.to(params.device)
        # the compiled blend reads crow / gid / alpha only: pixel centres and chunks on demand
        return Fragments(crow, gid, lambda: chunks_of(
            from_row_pointers(crow, gid, cam.width, params.dtype)), alpha=alpha)
    frags = build_fragment_list(proj.depths.detach(), boxes, _box_test(params, boxes, limit),
                                _exact_rule(params), cam.width, cam.height, chunk_size,
                                params.dtype)
    return Fragments(frags.crow, frags.gid, lambda: chunks_of(frags))


def _make_chunk(pc: PixelChunk, gid: Tensor, centres: tuple[Tensor, Tensor], m: int) -> _Chunk:
    """The fragments of pc out of the global gid / centres [F] -> _Chunk (m Gaussians)."""
    f0, f1 = pc.f0, pc.f1
    return _Chunk(pc.p0, pc.p1, gid[f0:f1], centres[0][f0:f1], centres[1][f0:f1],
                  start=pc.start, end=pc.end,
                  pattern=blend_pattern(pc.crow, pc.row, gid[f0:f1], m))


# ------------------------------------------------------------------------------- blending

def _chunk_forward(params: Tensor, chunk: _Chunk) -> tuple[Tensor, ...]:
    """-> alpha, T before, weight, and for the backward dx, dy, u, v, exp(-d2/2), each [F]."""
    dx, dy, u, v, _, gauss, alpha = _alpha_terms(params.index_select(0, chunk.gid), chunk.px,
                                                 chunk.py)
    trans = torch.exp(_log_transmittance(alpha, chunk.start))
    return alpha, trans, alpha * trans, dx, dy, u, v, gauss


def _alpha_grad(grad_w: Tensor, alpha: Tensor, trans: Tensor, weight: Tensor,
                chunk: _Chunk) -> Tensor:
    """dL/dw [F] -> dL/dalpha [F] through w_f = alpha_f * prod_{j<f} (1 - alpha_j).

    dL/dalpha_f = T_f dL/dw_f - (sum_{j>f, same pixel} w_j dL/dw_j) / (1 - alpha_f); the
    suffix sums come from one float64 cumsum (see _log_transmittance).
    """
    cs = padded_cumsum((weight * grad_w).double())
    behind = exclusive_suffix(cs, chunk.end)
    return trans * grad_w - behind.to(alpha.dtype) / (1.0 - alpha)


def _param_grad(grad_alpha: Tensor, saved: tuple[Tensor, ...], chunk: _Chunk) -> Tensor:
    """dL/dalpha [F] -> dL/dparams [M, 6] (mean x, mean y, conic a, b, c, opacity).

    alpha = o exp(-d2 / 2) (zero gradient where clamped), d2 = dx u + dy v with
    (u, v) = conic @ (dx, dy): dd2/dmean = 2 (u, v), dd2/d(a, b, c) = (dx^2, 2 dx dy, dy^2).
    """
    alpha, _, _, dx, dy, u, v, gauss = saved
    g = torch.where(alpha < ALPHA_MAX, grad_alpha, torch.zeros_like(grad_alpha))
    h = (g * alpha).neg_()  # = 2 dL/dd2, since dalpha/dd2 = -alpha / 2
    h_dx = h * dx
    per_frag = torch.stack([h * u, h * v, 0.5 * h_dx * dx, h_dx * dy, 0.5 * h * dy * dy,
                            g * gauss], dim=1)
    return chunk.pattern.scatter_matrix(per_frag.dtype) @ per_frag


class _ChunkWeights(torch.autograd.Function):
    """params [M, 6] -> blend weights w = alpha * T_before [F] of one chunk's fragments.

    Hand-written backward: it keeps 8 floats per fragment instead of autograd's ~20 and
    runs ~3x fewer ops.  Checked by gradcheck and against the autograd path.
    """

    @staticmethod
    def forward(ctx, params: Tensor, chunk: _Chunk) -> Tensor:
        saved = _chunk_forward(params, chunk)
        ctx.save_for_backward(*saved)
        ctx.chunk = chunk
        return saved[2]

    @staticmethod
    def backward(ctx, grad_w: Tensor):
        saved = ctx.saved_tensors
        alpha, trans, weight = saved[:3]
        grad_alpha = _alpha_grad(grad_w.to(alpha.dtype), alpha, trans, weight, ctx.chunk)
        return _param_grad(grad_alpha, saved, ctx.chunk), None


class _SparseBlend(torch.autograd.Function):
    """out[rows, C] = W @ feats, W's nonzeros = per-fragment weights [F] in CSR order.

    Custom backward so neither pass materialises [F, C]: grad_feats = W^T @ g and
    grad_weights = (g @ feats^T) sampled at W's pattern, both MKL CSR kernels.
    """

    @staticmethod
    def forward(ctx, weights: Tensor, feats: Tensor, pattern: BlendPattern) -> Tensor:
        ctx.save_for_backward(weights, feats)
        ctx.pattern = pattern
        return pattern.matrix(weights) @ feats

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        weights, feats = ctx.saved_tensors
        pattern: BlendPattern = ctx.pattern
        grad_out = grad_out.contiguous()
        grad_w = grad_f = None
        if ctx.needs_input_grad[0]:
            grad_w = torch.sparse.sampled_addmm(pattern.matrix(weights), grad_out, feats.T,
                                                beta=0.0).values()
        if ctx.needs_input_grad[1]:
            grad_f = pattern.transposed(weights) @ grad_out
        return grad_w, grad_f, None


def _weights_autograd(params: Tensor, chunk: _Chunk) -> Tensor:
    alpha, _ = fragment_alpha(params, chunk.gid, chunk.px, chunk.py)
    return alpha * torch.exp(_log_transmittance(alpha, chunk.start))


def fragment_weights(proj: EWAProjection, frags: Fragments,
                     analytic_backward: bool = True) -> list[Tensor]:
    """-> per chunk, the blend weights [F_chunk], differentiable w.r.t. the projection."""
    params = _pack_params(proj)
    if analytic_backward:
        return [_ChunkWeights.apply(params, chunk) for chunk in frags.chunks]
    return [_weights_autograd(params, chunk) for chunk in frags.chunks]


def composite(proj: EWAProjection, frags: Fragments, weights: list[Tensor], channels: Tensor,
              background: Tensor | None) -> RenderOutput:
    """channels [M, C], weights from fragment_weights() -> [H, W, C] / [H, W] / [H, W]."""
    cam = proj.camera
    n_ch = channels.shape[-1]
    # Depth numerator and alpha ride along as two extra columns of the same matmul.
    feats = torch.cat([channels, proj.depths[:, None].to(channels),
                       torch.ones_like(channels[:, :1])], dim=-1)
    rows = [_SparseBlend.apply(w.to(feats.dtype), feats, chunk.pattern)
            for w, chunk in zip(weights, frags.chunks)]
    out = (rows[0] if len(rows) == 1 else torch.cat(rows, 0)).reshape(cam.height, cam.width,
                                                                       n_ch + 2)
    # split, not indexing: each slice's backward would zero-fill a whole [H, W, C + 2]
    color, depth_num, alpha = out.split([n_ch, 1, 1], dim=-1)
    depth_num, alpha = depth_num.squeeze(-1), alpha.squeeze(-1)
    if background is not None:
        color = color + (1.0 - alpha)[..., None] * background.to(color)
    return RenderOutput(channels=color, depth=depth_num / alpha.clamp_min(1e-10), alpha=alpha)


# ----------------------------------------------------------------------------- rasterizer

def resolve_kernel(kernel: str | None, owner: str) -> str:
    """rasterizer.for_3dgs.kernel -> "numba" or "torch".

    None / "auto": numba where it imports, else the torch reference.  "numba" without numba
    installed is an error naming the fix.
    """
    if kernel in (None, "auto"):
        return "numba" if numba_ewa.available() else "torch"
    if kernel not in KERNELS:
        raise ValueError(f"{owner}: rasterizer.for_3dgs.kernel must be one of "
                         f"{('auto', *KERNELS)}, got {kernel!r}")
    if kernel == "numba" and not numba_ewa.available():
        raise ImportError(f"{owner}: rasterizer.for_3dgs.kernel=numba needs numba "
                          "(pip install numba); or use rasterizer.for_3dgs.kernel=torch")
    return kernel


KERNELS = ("numba", "torch")


def composite_compiled(proj: EWAProjection, frags: Fragments, channels: Tensor,
                       background: Tensor | None) -> RenderOutput:
    """composite() with the compiled kernel (numba_ewa): one fused pass per pixel, no blend
    matrix; under no_grad (evaluation, viewer) nothing is saved, with grad only the inputs
    (the backward recomputes per-fragment values).  Same values as composite() to float
    rounding."""
    cam = proj.camera
    params = _pack_params(proj)
    depths = proj.depths.to(channels.dtype)
    if _needs_grad(proj, channels):
        color, depth_num, alpha = EWABlend.apply(params, depths, channels, frags.crow,
                                                 frags.gid, cam.width, ALPHA_MAX, frags.alpha)
    else:
        color, depth_num, alpha = ewa_blend(params.detach(), frags.crow, frags.gid, cam.width,
                                            channels.detach(), depths.detach(), ALPHA_MAX,
                                            frags.alpha)
    return _output(cam, color, depth_num, alpha, channels.device, background)


@torch.no_grad()
def render_direct(proj: EWAProjection, channels: Tensor,
                  background: Tensor | None) -> RenderOutput:
    """A no-grad render with the compiled kernel straight from the boxes: no fragment list
    is built or kept (one pass, pixels stop being tested once saturated): the viewer's and
    evaluation's path when the Projection is rendered once.  Same values as composite()."""
    cam = proj.camera
    params = _pack_params(proj)
    boxes, lim2 = _pixel_boxes(params, cam.width, cam.height)
    _, rank_to_id = depth_ranks(proj.depths)
    color, depth_num, alpha = ewa_render_direct(
        params, rank_to_id, boxes, _candidate_limit(lim2), cam.width, cam.height, channels,
        proj.depths.to(channels.dtype), ALPHA_MIN, ALPHA_MAX, MAHALANOBIS2_MAX, T_MIN)
    return _output(cam, color, depth_num, alpha, channels.device, background)


def _output(cam: Camera, color: Tensor, depth_num: Tensor, alpha: Tensor, device,
            background: Tensor | None) -> RenderOutput:
    """Flat per-pixel sums [P, C], [P], [P] -> RenderOutput (background, expected depth)."""
    color = color.reshape(cam.height, cam.width, -1).to(device)
    alpha = alpha.reshape(cam.height, cam.width).to(device)
    depth_num = depth_num.reshape(cam.height, cam.width).to(device)
    if background is not None:
        color = color + (1.0 - alpha)[..., None] * background.to(color)
    return RenderOutput(channels=color, depth=depth_num / alpha.clamp_min(1e-10), alpha=alpha)


def _needs_grad(proj: EWAProjection, *tensors: Tensor | None) -> bool:
    if not torch.is_grad_enabled():
        return False
    return any(t is not None and t.requires_grad
               for t in (proj.means2d, proj.conics, proj.opacities, proj.depths, *tensors))


class TorchRasterizer:
    """CPU/any-device 3DGS rasterizer differentiable by autograd.

    kernel: "numba" builds the fragment list and blends (forward and hand-written backward)
    with the compiled CPU kernels of numba_ewa.py; "torch" with tensor ops (the reference,
    any device); "auto" (default): numba where it imports (CUDA tensors always take the torch
    path).  Both give the same fragments bit for bit and renders / gradients to float
    rounding.

    chunk_size bounds the fragments (and candidate pixels) processed at once; it never
    changes the result.  analytic_backward=False (torch path only) routes alphas/transmittance
    through autograd instead of the hand-written backward (slower, more memory; a cross-check).

    Per Projection it caches the fragments (no grad) and the blend weights (with grad, one
    entry per grad mode): render all channel sets of a step from one Projection, then call
    backward once, as with any shared autograd graph.
    """

    primitives = frozenset({"3dgs"})

    def __init__(self, eps2d: float = 0.3, chunk_size: int = 1 << 21,
                 analytic_backward: bool = True, kernel: str | None = "auto",
                 projection: str | None = None):
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        self.eps2d = float(eps2d)
        self.chunk_size = int(chunk_size)
        self.analytic_backward = bool(analytic_backward)
        self.kernel = resolve_kernel(kernel, type(self).__name__)
        # The projection's kernel: the same as the raster kernel unless set (the tests pin a
        # torch projection to compare the raster kernels on identical inputs).
        self.projection = self.kernel if projection is None else resolve_kernel(
            projection, type(self).__name__)

    def _kernel_for(self, proj: EWAProjection) -> str:
        """numba runs on CPU tensors only; CUDA tensors take the torch path."""
        return self.kernel if proj.means2d.device.type == "cpu" else "torch"

    def project(self, means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor,
                camera: Camera) -> EWAProjection:
        if self.projection == "numba" and means.device.type == "cpu":
            return self._project_compiled(means, quats, scales, opacities, camera)
        means2d, cov2d, depths = ewa_project(means, quats, scales, camera, self.eps2d)
        with torch.no_grad():
            ids = torch.nonzero(visible_mask(means2d, cov2d, depths, camera)).squeeze(1)
        means2d, cov2d, depths = means2d[ids], cov2d[ids], depths[ids]
        conics, _ = conics_from_cov(cov2d)  # after culling: degenerate cov2d never inverted
        return EWAProjection(ids=ids, means2d=means2d, conics=conics, depths=depths,
                             radii=footprint_radii(cov2d.detach()),
                             opacities=opacities.index_select(0, ids), camera=camera)

    def _project_compiled(self, means: Tensor, quats: Tensor, scales: Tensor,
                          opacities: Tensor, camera: Camera) -> EWAProjection:
        """project() with the compiled kernel and its hand-written backward (numba_ewa):
        the same Projection as the tensor-op path to float rounding."""
        consts = projection_constants(camera, camera.near, camera.far, self.eps2d, FOV_CLAMP)
        ids, means2d, conics, depths, radii = EWAProject.apply(means, quats, scales,
                                                               camera.viewmat, consts)
        return EWAProjection(ids=ids, means2d=means2d, conics=conics, depths=depths,
                             radii=radii, opacities=opacities.index_select(0, ids), camera=camera)

    def fragments(self, proj: EWAProjection) -> Fragments:
        """Cached per Projection (keyed with chunk_size, which shapes the chunks; both kernels
        give the same fragments)."""
        key = (_CACHE_KEY, self.chunk_size)
        if key not in proj.cache:
            proj.cache[key] = build_fragments(proj, self.chunk_size, self._kernel_for(proj))
        return proj.cache[key]

    def weights(self, proj: EWAProjection) -> list[Tensor]:
        """Blend weights, shared by every render of this Projection in the current grad mode.

        Renders of several channel sets (RGB, semantic, instance) then differ only in the
        sparse matmul, and autograd sums their weight gradients before a single backward
        through alpha/transmittance.
        """
        frags = self.fragments(proj)
        key = (_CACHE_KEY, "weights", self.chunk_size, self.analytic_backward,
               torch.is_grad_enabled())
        if key not in proj.cache:
            proj.cache[key] = fragment_weights(proj, frags, self.analytic_backward)
        return proj.cache[key]

    def render(self, proj: EWAProjection, channels: Tensor,
               background: Tensor | None = None) -> RenderOutput:
        check_render_inputs(proj, channels, type(self).__name__, EWAProjection)
        if self._kernel_for(proj) == "numba" and self.analytic_backward:
            if (_CACHE_KEY, self.chunk_size) not in proj.cache \
                    and not _needs_grad(proj, channels, background):
                return render_direct(proj, channels, background)  # no list needed
            return composite_compiled(proj, self.fragments(proj), channels, background)
        return composite(proj, self.fragments(proj), self.weights(proj), channels, background)
