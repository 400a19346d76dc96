"""Compiled (numba) CPU kernels for the 3DGS EWA rasterizer: fragment list and no-grad blend.

Hand-written because no library enumerates splat fragments on the CPU; numba compiles these
loops at first use (wheels ship their own LLVM: no compiler on the user's machine).  They do
exactly what ``torch_3dgs.build_fragments`` does with ~30 tensor ops, in three passes over
the boxes instead of materialising every candidate:

1. the boxes are binned by image row, each row's in depth order;
2. per row (rows in parallel), the pixels of each box passing the candidate test *and* the
   exact per-pixel rule are listed, then stably bucketed by column: visiting Gaussians in
   depth order leaves every pixel's list sorted by depth rank, i.e. in the order of the torch
   path's radix sort on ``pixel * M + rank``, with no sort at all;
3. the saturation cut, with the torch path's arithmetic (fragments.saturation_keep): one
   float64 running sum of ``log1p(-alpha)`` over the whole (pixel-major) list.

Every comparison repeats the torch path's float operations in the same dtype and order
(constants are passed in that dtype), so the fragment list is the same bit for bit; the only
possible difference is a 1-ulp ``exp`` / ``log1p`` libm difference landing exactly on a
threshold (tests/rasterizers/test_numba_kernel.py checks equality on several scenes).

numba is imported on first use only (``available()``), so importing psplat never needs it.
"""

from __future__ import annotations

import math
import os
import threading
from functools import lru_cache

import numpy as np
import torch
from torch import Tensor


def available() -> bool:
    """True when numba imports (the compiled kernels can be used)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


# The threading layer psplat asks numba for (unless NUMBA_THREADING_LAYER names one).
LAYER = "workqueue"


def _numba():
    """numba, with the threading layer chosen before anything can start numba's pool.

    "workqueue" (numba's own pthreads pool): never "omp", whose pool is the *system* libgomp
    next to the copy torch bundles (torch/lib/libgomp.so.1): two OpenMP runtimes in one
    process, each with its own spinning workers (measured on 2 cores: a tiny render
    100-400 ms with "omp", 5-30 ms with "workqueue"), and a known source of crashes.  numba
    fixes the layer at the first launch of its pool, and *any* threading call launches it:
    numba.set_num_threads in `_threads` did, before `_kernels()` had set the layer, so a
    process whose first call was `_threads` (a test, a benchmark) got "omp" and both
    runtimes (issue 33).  Hence one function, called by both.  The layer goes into the
    environment too: numba re-reads its config from the environment whenever a NUMBA_*
    variable changed (config.reload_config, at every compile), which would reset an
    attribute set by hand.  workqueue does not allow concurrent launches, hence _LOCK.
    """
    import numba

    if "NUMBA_THREADING_LAYER" not in os.environ:
        os.environ["NUMBA_THREADING_LAYER"] = LAYER
        numba.config.THREADING_LAYER = LAYER
    return numba


@lru_cache(maxsize=1)
def _kernels():
    """(fragments, blend, blend_backward, render_direct, project_forward, project_backward,
    fragment_alpha), compiled on first call (or loaded from numba's on-disk cache), each
    behind one lock (workqueue: one launch at a time; a viewer may render from another
    thread)."""
    _numba()
    from psplat.rasterizers import _numba_ewa_kernels as k

    def locked(fn):
        def call(*args):
            with _LOCK:
                return fn(*args)
        return call

    from psplat.rasterizers import _numba_project_kernels as kp

    return (locked(k.fragments), locked(k.blend), locked(k.blend_backward),
            locked(k.render_direct), locked(kp.project_forward), locked(kp.project_backward),
            locked(k.fragment_alpha))


_LOCK = threading.Lock()


def _np(t: Tensor) -> np.ndarray:
    return t.detach().contiguous().cpu().numpy()


def _threads(rows: int) -> int:
    """Threads for a kernel over `rows` independent items (image rows, Gaussians): torch's
    setting (what a user tunes), at most one per item, at most numba's pool, and at most
    PSPLAT_NUMBA_THREADS when that is set (a knob, unset by default).

    numba.set_num_threads is per calling thread (a thread-local mask), so it is set here, in
    the thread that launches the kernel next, every time.  (Until issue 33 the kernels were
    capped at one thread after SIGSEGVs on 2 threads; docs/performance.md, "The numba
    kernels on every thread count", says what was found and why the cap went.)"""
    numba = _numba()
    n = max(1, min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS, rows))
    cap = os.environ.get("PSPLAT_NUMBA_THREADS")
    if cap:
        n = max(1, min(n, int(cap)))
    numba.set_num_threads(n)
    return n


def _centres(width: int, height: int, dtype) -> tuple[np.ndarray, np.ndarray]:
    """-> pixel-centre x [W], y [H] (i + 0.5) in dtype."""
    return (np.arange(width, dtype=dtype) + dtype.type(0.5),
            np.arange(height, dtype=dtype) + dtype.type(0.5))


def ewa_fragment_list(params: Tensor, rank_to_id: Tensor, boxes, limit: Tensor, width: int,
                      height: int, alpha_min: float, alpha_max: float, d2_max: float,
                      t_min: float) -> tuple[Tensor, Tensor, Tensor]:
    """params [M, 6] (torch_3dgs._pack_params), rank_to_id [M], boxes (fragments.PixelBoxes),
    limit [M] candidate d2 bound -> (crow [H*W + 1], gid [F]) int64: the kept
    fragments grouped by pixel, each pixel's in depth order (torch_3dgs.build_fragments),
    and alpha [F] in params' dtype: each fragment's opacity, bit for bit what the blend
    would compute from these params (so it computes no exp of its own)."""
    fragments = _kernels()[0]
    prm = _np(params)
    consts = np.array([0.5, d2_max, alpha_min, alpha_max, 2.0, 0.0], dtype=prm.dtype)
    box = (_np(b) for b in (boxes.x0, boxes.y0, boxes.bw, boxes.bh))
    crow, gid, alpha = fragments(prm, _np(rank_to_id), *box, _np(limit), consts,
                                 math.log(t_min), *_centres(width, height, prm.dtype),
                                 _threads(height))
    return torch.from_numpy(crow), torch.from_numpy(gid), torch.from_numpy(alpha)


def _fragment_alpha(prm: np.ndarray, crow: np.ndarray, gid: np.ndarray, width: int,
                    alpha_max: float) -> np.ndarray:
    """alpha [F] of a list (crow, gid) under params prm, computed (_kernels()[6])."""
    height = (crow.shape[0] - 1) // width
    return _kernels()[6](prm, crow, gid, *_centres(width, height, prm.dtype),
                         prm.dtype.type(alpha_max), _threads(height))


def _blend(alpha: np.ndarray, crow: np.ndarray, gid: np.ndarray, width: int,
           channels: Tensor, depths: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The compiled forward blend -> channels [P, C], depth numerator [P], alpha [P], in
    channels' dtype (accumulated in float64)."""
    out, dnum, acc = _kernels()[1](crow, gid, alpha, _np(channels), _np(depths), width,
                                   _threads((crow.shape[0] - 1) // width))
    dtype = channels.dtype
    return (torch.from_numpy(out), torch.from_numpy(dnum).to(dtype),
            torch.from_numpy(acc).to(dtype))


def ewa_blend(params: Tensor, crow: Tensor, gid: Tensor, width: int, channels: Tensor,
              depths: Tensor, alpha_max: float,
              alpha: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """No-grad forward blend of a fragment list -> channels [P, C], depth numerator [P],
    alpha [P], in channels' dtype (accumulated in float64).  alpha [F]: the fragments'
    opacities under params (ewa_fragment_list's), computed here when None."""
    crow_np, gid_np = _np(crow), _np(gid)
    a = (_fragment_alpha(_np(params), crow_np, gid_np, width, alpha_max) if alpha is None
         else _np(alpha))
    return _blend(a, crow_np, gid_np, width, channels, depths)


def ewa_render_direct(params: Tensor, rank_to_id: Tensor, boxes, limit: Tensor, width: int,
                      height: int, channels: Tensor, depths: Tensor, alpha_min: float,
                      alpha_max: float, d2_max: float,
                      t_min: float) -> tuple[Tensor, Tensor, Tensor]:
    """No-grad forward straight from the boxes (no fragment list; a viewer frame) ->
    channels [P, C], depth numerator [P], alpha [P] in channels' dtype.  Arguments as
    ewa_fragment_list, plus channels [M, C] and depths [M]."""
    prm = _np(params)
    consts = np.array([0.5, d2_max, alpha_min, alpha_max, 2.0, 0.0], dtype=prm.dtype)
    box = (_np(b) for b in (boxes.x0, boxes.y0, boxes.bw, boxes.bh))
    out, dnum, alpha = _kernels()[3](prm, _np(rank_to_id), *box, _np(limit), consts, t_min,
                                     *_centres(width, height, prm.dtype), _np(channels),
                                     _np(depths), _threads(height))
    dtype = channels.dtype
    return (torch.from_numpy(out).to(dtype), torch.from_numpy(dnum).to(dtype),
            torch.from_numpy(alpha).to(dtype))


class EWABlend(torch.autograd.Function):
    """(params [M, 6], depths [M], channels [M, C]) -> (channels [P, C], depth numerator [P],
    alpha [P]) over a fragment list (crow, gid), with the compiled forward and a hand-written
    compiled backward (gradcheck'ed in float64 in tests/rasterizers/test_numba_kernel.py).
    alpha [F]: the fragments' opacities under params' values (the list's own, from
    ewa_fragment_list), computed from params when None.  Saves its inputs and alpha: the
    other per-fragment values are recomputed in the backward."""

    @staticmethod
    def forward(ctx, params: Tensor, depths: Tensor, channels: Tensor, crow: Tensor,
                gid: Tensor, width: int, alpha_max: float, alpha: Tensor | None = None):
        crow_np, gid_np = _np(crow), _np(gid)
        a = (_fragment_alpha(_np(params), crow_np, gid_np, width, alpha_max)
             if alpha is None else _np(alpha))
        ctx.save_for_backward(params, depths, channels)
        ctx.lists = crow_np, gid_np, a
        ctx.width, ctx.alpha_max = width, alpha_max
        return _blend(a, crow_np, gid_np, width, channels, depths)

    @staticmethod
    def backward(ctx, g_out: Tensor, g_dnum: Tensor, g_alpha: Tensor):
        params, depths, channels = ctx.saved_tensors
        crow, gid, alpha = ctx.lists
        prm = _np(params)
        height = (crow.shape[0] - 1) // ctx.width
        max_len = max(int(np.diff(crow).max()), 1) if crow.shape[0] > 1 else 1
        f64 = (lambda g: np.zeros(crow.shape[0] - 1) if g is None
               else _np(g).astype(np.float64, copy=False))
        g_o = _np(channels.new_zeros(crow.shape[0] - 1, channels.shape[1]) if g_out is None
                  else g_out.to(channels.dtype))
        g_prm, g_feat, g_z = _kernels()[2](
            prm, crow, gid, alpha, *_centres(ctx.width, height, prm.dtype), _np(channels),
            _np(depths), prm.dtype.type(ctx.alpha_max), g_o.reshape(crow.shape[0] - 1, -1),
            f64(g_dnum).reshape(-1), f64(g_alpha).reshape(-1), _threads(height), max_len)
        return (torch.from_numpy(g_prm).to(params), torch.from_numpy(g_z).to(depths),
                torch.from_numpy(g_feat).to(channels), None, None, None, None, None)


# ----------------------------------------------------------------------------- projection

def projection_constants(camera, near: float, far: float, eps2d: float,
                         fov_clamp: float) -> np.ndarray:
    """-> the float64 constants of _numba_project_kernels (see its docstring)."""
    K = camera.K.double()
    fx, fy, cx, cy = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    w, h = camera.width, camera.height
    return np.array([fx, fy, cx, cy,
                     (w - cx) / fx + fov_clamp * 0.5 * w / fx, cx / fx + fov_clamp * 0.5 * w / fx,
                     (h - cy) / fy + fov_clamp * 0.5 * h / fy, cy / fy + fov_clamp * 0.5 * h / fy,
                     near, far, eps2d, w, h], dtype=np.float64)


class EWAProject(torch.autograd.Function):
    """(means [N, 3], quats [N, 4], scales [N, 3]) -> the visible Gaussians' (ids [M] long,
    means2d [M, 2], conics [M, 3], depths [M], radii [M, 2] int32) with the compiled kernels
    of _numba_project_kernels: the same values as torch_3dgs's tensor-op projection to float
    rounding, and a hand-written backward (float64 gradcheck in
    tests/rasterizers/test_numba_projection.py).  Saves only its inputs and ids."""

    @staticmethod
    def forward(ctx, means: Tensor, quats: Tensor, scales: Tensor, viewmat: Tensor,
                consts: np.ndarray):
        fwd = _kernels()[4]
        dtype = means.dtype
        m = _np(means)
        q, s = _np(quats).astype(m.dtype, copy=False), _np(scales).astype(m.dtype, copy=False)
        view = viewmat.detach().double().cpu().numpy()
        _threads(int(means.shape[0]))  # parallel over Gaussians
        means2d, conics, depths, radii, visible = fwd(m, q, s, view, consts)
        ids = np.flatnonzero(visible)
        ctx.save_for_backward(means, quats, scales)
        ctx.view, ctx.consts, ctx.ids = view, consts, ids
        ids_t = torch.from_numpy(ids)
        ctx.mark_non_differentiable(ids_t)
        return (ids_t, torch.from_numpy(means2d[ids]).to(dtype),
                torch.from_numpy(conics[ids]).to(dtype), torch.from_numpy(depths[ids]).to(dtype),
                torch.from_numpy(radii[ids]))

    @staticmethod
    def backward(ctx, _g_ids, g_m2d: Tensor, g_con: Tensor, g_z: Tensor, _g_radii):
        means, quats, scales = ctx.saved_tensors
        m = _np(means)
        m_vis = ctx.ids.shape[0]
        # an output that got no gradient arrives as None: zeros of its shape
        g = [np.zeros(shape) if t is None else _np(t).astype(np.float64)
             for t, shape in ((g_m2d, (m_vis, 2)), (g_con, (m_vis, 3)), (g_z, (m_vis,)))]
        _threads(int(ctx.ids.shape[0]) or 1)  # parallel over the visible Gaussians
        g_means, g_quats, g_scales = _kernels()[5](
            m, _np(quats).astype(m.dtype, copy=False), _np(scales).astype(m.dtype, copy=False),
            ctx.view, ctx.consts, ctx.ids, *g)
        return (torch.from_numpy(g_means).to(means), torch.from_numpy(g_quats).to(quats),
                torch.from_numpy(g_scales).to(scales), None, None)
