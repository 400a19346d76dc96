"""numba kernels of numba_ewa.py (imported only through numba_ewa._kernels, so importing
psplat never needs numba).  Module-level functions so numba's on-disk cache (cache=True)
finds them again in the next process: the first process compiles (~10-40 s), later ones
load in well under a second.  See numba_ewa.py for what each computes and why."""

import numba
import numpy as np

njit = numba.njit(cache=True, nogil=True)

# Sums in the blend may be reassociated (vectorised); nothing else of fastmath (no NaN/inf
# assumptions).  The fragment list never uses it: its comparisons must be exact.
_SUMS = {"reassoc", "contract"}


@njit
def _test(prm, i, fx, fy, lim, c):
    """-> (valid, alpha) of the pixel centred at (fx, fy) and Gaussian i, with the torch
    path's arithmetic.

    c: 0.5, 9, ALPHA_MIN, ALPHA_MAX, 2, 0 in prm's dtype (numba would promote a Python
    float literal to float64).  The candidate test mirrors torch_3dgs._box_test,
    the exact one torch_3dgs._alpha_terms.
    """
    mx, my, a, b, cc, o = prm[i, 0], prm[i, 1], prm[i, 2], prm[i, 3], prm[i, 4], prm[i, 5]
    dx = mx - fx
    dy = my - fy
    d2c = (a * dx * dx + (c[4] * b * dx) * dy) + cc * dy * dy
    if not d2c <= lim:
        return False, c[5]
    u = a * dx + b * dy
    v = b * dx + cc * dy
    d2 = dx * u + dy * v
    alpha = o * np.exp(-(c[0] * d2))
    if alpha > c[3]:
        alpha = c[3]
    return (d2 <= c[1]) and (alpha >= c[2]), alpha

@njit
def _rows_of_boxes(order, y0, bw, bh, height):
    """-> (row pointers [H + 1], Gaussian ids) of each image row's boxes, depth order."""
    counts = np.zeros(height + 1, dtype=np.int64)
    for r in range(order.shape[0]):
        i = order[r]
        if bw[i] > 0:
            for y in range(y0[i], y0[i] + bh[i]):
                counts[y + 1] += 1
    ptr = np.cumsum(counts)
    fill = ptr[:-1].copy()
    ids = np.empty(ptr[-1], dtype=np.int64)
    for r in range(order.shape[0]):
        i = order[r]
        if bw[i] > 0:
            for y in range(y0[i], y0[i] + bh[i]):
                ids[fill[y]] = i
                fill[y] += 1
    return ptr, ids

@numba.njit(cache=True, nogil=True, parallel=True)
def fragments(prm, order, x0, y0, bw, bh, lim, c, log_t_min, xs, ys, n_part):
    """-> (crow [P + 1], gid [F], alpha [F]) of the kept fragments, grouped by pixel,
    depth-sorted; alpha (prm's dtype) as the blend computes it (_alpha), so the blend and
    its backward need no exp of their own.

    xs [W], ys [H]: pixel centres in prm's dtype.  Rows are independent (parallel, split
    over n_part threads interleaved, so a dense floor and a sparse ceiling balance): each
    row's valid fragments are found in depth order, then stably bucketed by column.  Only
    the saturation cut's float64 running sum is sequential, and it is one add per fragment:
    its log1p terms are computed per row, in parallel, beforehand.
    """
    width, height = xs.shape[0], ys.shape[0]
    rptr, rids = _rows_of_boxes(order, y0, bw, bh, height)
    # pass 1: an upper bound per row (the cheap candidate test, no exp) to size buffers
    bound = np.zeros(height + 1, dtype=np.int64)
    for part in numba.prange(n_part):  # interleaved rows: balanced
        for y in range(part, height, n_part):
            n = 0
            fy = ys[y]
            for k in range(rptr[y], rptr[y + 1]):
                i = rids[k]
                mx, a, b, cc, li = prm[i, 0], prm[i, 2], prm[i, 3], prm[i, 4], lim[i]
                dy = prm[i, 1] - fy
                for x in range(x0[i], x0[i] + bw[i]):
                    dx = mx - xs[x]
                    if ((a * dx * dx + (c[4] * b * dx) * dy) + cc * dy * dy) <= li:
                        n += 1
            bound[y + 1] = n
    base = np.cumsum(bound)
    tmp_g = np.empty(base[-1], dtype=np.int32)  # half the traffic of int64 (ids < 2^31)
    tmp_x = np.empty(base[-1], dtype=np.int32)
    tmp_a = np.empty(base[-1], dtype=prm.dtype)
    gid = np.empty(base[-1], dtype=np.int32)  # before the cut; out_g is int64
    alpha = np.empty(base[-1], dtype=prm.dtype)
    log_t = np.empty(base[-1], dtype=np.float64)
    per_pixel = np.zeros(width * height, dtype=np.int64)
    # pass 2: the exact rule, then a stable counting sort by column within the row, and each
    # fragment's log(1 - alpha) (the float32 log1p of the torch path, widened)
    for part in numba.prange(n_part):  # interleaved rows: balanced
        for y in range(part, height, n_part):
            n = base[y]
            for k in range(rptr[y], rptr[y + 1]):
                i = rids[k]
                for x in range(x0[i], x0[i] + bw[i]):
                    ok, a = _test(prm, i, xs[x], ys[y], lim[i], c)
                    if ok:
                        tmp_g[n] = i
                        tmp_x[n] = x
                        tmp_a[n] = a
                        n += 1
            row = per_pixel[y * width:(y + 1) * width]
            for j in range(base[y], n):
                row[tmp_x[j]] += 1
            fill = np.empty(width, dtype=np.int64)
            pos = base[y]
            for x in range(width):
                fill[x] = pos
                pos += row[x]
            for j in range(base[y], n):
                x = tmp_x[j]
                gid[fill[x]] = tmp_g[j]
                alpha[fill[x]] = tmp_a[j]
                log_t[fill[x]] = np.float64(np.log1p(-tmp_a[j]))
                fill[x] += 1
    # pass 3, sequential: keep iff cs_after - cs_start > log T_MIN, cs one running float64
    # sum over the whole pixel-major list, exactly as the torch path's global cumsum
    # (fragments.saturation_keep).  cs only decreases, so what a pixel keeps is a prefix.
    kept = np.zeros(width * height + 1, dtype=np.int64)
    acc = 0.0
    for y in range(height):
        k = base[y]
        for x in range(width):
            p = y * width + x
            acc_start = acc
            n = 0
            for _ in range(per_pixel[p]):
                acc += log_t[k]
                if acc - acc_start > log_t_min:
                    n += 1
                k += 1
            kept[p + 1] = n
    crow = np.cumsum(kept)
    # pass 4: each row's kept prefixes, in parallel
    out_g = np.empty(crow[-1], dtype=np.int64)
    out_a = np.empty(crow[-1], dtype=prm.dtype)
    for part in numba.prange(n_part):  # interleaved rows: balanced
        for y in range(part, height, n_part):
            k = base[y]
            for p in range(y * width, (y + 1) * width):
                o = crow[p]
                for j in range(kept[p + 1]):
                    out_g[o + j] = gid[k + j]
                    out_a[o + j] = alpha[k + j]
                k += per_pixel[p]
    return crow, out_g, out_a

@njit
def _alpha(prm, i, fx, fy, half, amax):
    """-> alpha of a listed fragment (_test's arithmetic; every listed fragment passed
    its rule)."""
    dx = prm[i, 0] - fx
    dy = prm[i, 1] - fy
    u = prm[i, 2] * dx + prm[i, 3] * dy
    v = prm[i, 3] * dx + prm[i, 4] * dy
    a = prm[i, 5] * np.exp(-(half * (dx * u + dy * v)))
    if a > amax:
        a = amax
    return a

@numba.njit(cache=True, nogil=True, parallel=True)
def fragment_alpha(prm, crow, gid, xs, ys, amax, n_part):
    """-> alpha [F] of a fragment list (what `fragments` returns with it), for a list
    given without (EWABlend's gradcheck perturbs params under a fixed list)."""
    width, height = xs.shape[0], ys.shape[0]
    half = xs[0]  # the first pixel centre is 0.5, in prm's dtype
    out = np.empty(gid.shape[0], dtype=prm.dtype)
    for part in numba.prange(n_part):  # interleaved rows: balanced
        for y in range(part, height, n_part):
            for p in range(y * width, (y + 1) * width):
                for k in range(crow[p], crow[p + 1]):
                    out[k] = _alpha(prm, gid[k], xs[p - y * width], ys[y], half, amax)
    return out

@numba.njit(cache=True, nogil=True, parallel=True, fastmath=_SUMS)
def blend(crow, gid, alpha, feats, depths, width, n_part):
    """Forward: -> out [P, C] (feats' dtype), depth_num [P], alpha [P] (float64), each
    accumulated in float64 per pixel, image rows in parallel; w = alpha * T with T a
    float64 running product front to back."""
    n_pix = crow.shape[0] - 1
    n_ch = feats.shape[1]
    height = n_pix // width
    out = np.empty((n_pix, n_ch), dtype=feats.dtype)
    dnum = np.zeros(n_pix, dtype=np.float64)
    acc_a = np.zeros(n_pix, dtype=np.float64)
    for part in numba.prange(n_part):  # interleaved rows: balanced
        for y in range(part, height, n_part):
            acc = np.empty(n_ch, dtype=np.float64)
            for p in range(y * width, (y + 1) * width):
                acc[:] = 0.0
                t = 1.0
                d = 0.0
                for k in range(crow[p], crow[p + 1]):
                    i = gid[k]
                    a = np.float64(alpha[k])
                    w = a * t
                    fi = feats[i]
                    for ch in range(n_ch):
                        acc[ch] += w * fi[ch]
                    d += w * depths[i]
                    t *= 1.0 - a
                for ch in range(n_ch):
                    out[p, ch] = acc[ch]
                dnum[p] = d
                acc_a[p] = 1.0 - t
    return out, dnum, acc_a

@numba.njit(cache=True, nogil=True, parallel=True, fastmath=_SUMS)
def blend_backward(prm, crow, gid, alpha, xs, ys, feats, depths, amax, g_out, g_dnum,
                   g_alpha, n_part, max_len):
    """Backward of blend: -> dL/dprm [M, 6], dL/ddepths [M] (float64), dL/dfeats [M, C]
    (feats' dtype, as g_out: the largest buffer, one per thread, so no float64 copy).

    Per pixel, back to front: dL/dw_f = g_out . feats_f + g_dnum z_f + g_alpha, and
    dL/dalpha_f = T_f dL/dw_f - (sum_{j>f} w_j dL/dw_j) / (1 - alpha_f) (the suffix
    accumulated on the way); then the chain through alpha = min(amax, o exp(-d2 / 2)) (no
    gradient where clamped, i.e. alpha == amax, as torch_3dgs._param_grad's alpha < amax;
    exp(-d2 / 2) = alpha / o there).  Rows are split over n_part threads (interleaved, for
    balance), each with its own accumulators, summed in parallel at the end: no write
    races.  max_len: the longest pixel list (sizes the per-thread T buffer).
    """
    n_ch = feats.shape[1]
    m = feats.shape[0]
    width = xs.shape[0]
    height = ys.shape[0]
    g_prm = np.empty((n_part, m, 6), dtype=np.float64)
    g_feat = np.empty((n_part, m, n_ch), dtype=feats.dtype)  # as the torch path's CSR matmul
    g_z = np.empty((n_part, m), dtype=np.float64)
    for part in numba.prange(n_part):
        gp, gf, gz = g_prm[part], g_feat[part], g_z[part]
        gp[:] = 0.0  # zeroed by the thread that uses it
        gf[:] = 0.0
        gz[:] = 0.0
        trans = np.empty(max_len, dtype=np.float64)
        for y in range(part, height, n_part):
            fy = ys[y]
            for x in range(width):
                p = y * width + x
                fx = xs[x]
                go = g_out[p]
                gd = g_dnum[p]
                f0 = crow[p]
                f1 = crow[p + 1]
                t = 1.0
                for k in range(f0, f1):  # T before each fragment
                    trans[k - f0] = t
                    t *= 1.0 - np.float64(alpha[k])
                behind = 0.0
                for k in range(f1 - 1, f0 - 1, -1):
                    i = gid[k]
                    a = np.float64(alpha[k])
                    t = trans[k - f0]
                    w = a * t
                    fi = feats[i]
                    gfi = gf[i]
                    gw = gd * depths[i] + g_alpha[p]
                    for ch in range(n_ch):
                        gw += go[ch] * fi[ch]
                        gfi[ch] += w * go[ch]
                    gz[i] += w * gd
                    if alpha[k] < amax:
                        ga = t * gw - behind / (1.0 - a)
                        dx = prm[i, 0] - fx
                        dy = prm[i, 1] - fy
                        u = prm[i, 2] * dx + prm[i, 3] * dy
                        v = prm[i, 3] * dx + prm[i, 4] * dy
                        h = -ga * a  # = 2 dL/dd2
                        gp[i, 0] += h * u
                        gp[i, 1] += h * v
                        gp[i, 2] += 0.5 * h * dx * dx
                        gp[i, 3] += h * dx * dy
                        gp[i, 4] += 0.5 * h * dy * dy
                        gp[i, 5] += ga * (a / prm[i, 5])
                    behind += w * gw
    if n_part == 1:
        return g_prm[0], g_feat[0], g_z[0]
    # the parts' sum, Gaussians in parallel
    for i in numba.prange(m):
        for part in range(1, n_part):
            for j in range(6):
                g_prm[0, i, j] += g_prm[part, i, j]
            for ch in range(n_ch):
                g_feat[0, i, ch] += g_feat[part, i, ch]
            g_z[0, i] += g_z[part, i]
    return g_prm[0], g_feat[0], g_z[0]



@numba.njit(cache=True, nogil=True, parallel=True, fastmath=_SUMS)
def render_direct(prm, order, x0, y0, bw, bh, lim, c, t_min, xs, ys, feats, depths,
                  n_part):
    """No-grad forward without a fragment list: -> out [P, C] (feats' dtype), depth_num [P],
    alpha [P] (float64).

    Rows in parallel; per row, the boxes in depth order are composited straight into the
    pixels (the tile-rasterizer scheme): the same per-pixel rule as `fragments` (_test), the
    saturation cut on a float64 running transmittance (T after <= T_MIN ends the pixel and
    the fragment is not added), and each pixel stops being tested once done.  Equal to
    fragments + blend up to float rounding (a cut can only differ on an exact tie).

    Channels accumulate in a float64 buffer of one row (per thread), rounded once into out
    at the row's end: the same values as a float64 image rounded afterwards, without that
    image (P x C x 8 bytes, 125 MB at 640x480 x 51) or the serial-ish pass converting it.
    """
    width, height = xs.shape[0], ys.shape[0]
    n_ch = feats.shape[1]
    rptr, rids = _rows_of_boxes(order, y0, bw, bh, height)
    out = np.empty((width * height, n_ch), dtype=feats.dtype)
    dnum = np.zeros(width * height, dtype=np.float64)
    acc_a = np.zeros(width * height, dtype=np.float64)
    for part in numba.prange(n_part):  # interleaved rows: balanced
        row = np.empty((width, n_ch), dtype=np.float64)  # this part's row of channels
        for y in range(part, height, n_part):
            trans = np.ones(width, dtype=np.float64)
            done = np.zeros(width, dtype=np.bool_)
            row[:] = 0.0
            left = width
            for k in range(rptr[y], rptr[y + 1]):
                if left == 0:
                    break
                i = rids[k]
                for x in range(x0[i], x0[i] + bw[i]):
                    if done[x]:
                        continue
                    ok, a32 = _test(prm, i, xs[x], ys[y], lim[i], c)
                    if not ok:
                        continue
                    a = np.float64(a32)
                    t_after = trans[x] * (1.0 - a)
                    if t_after <= t_min:
                        done[x] = True
                        left -= 1
                        continue
                    w = a * trans[x]
                    p = y * width + x
                    fi = feats[i]
                    rx = row[x]
                    for ch in range(n_ch):
                        rx[ch] += w * fi[ch]
                    dnum[p] += w * depths[i]
                    acc_a[p] += w
                    trans[x] = t_after
            p0 = y * width
            for x in range(width):
                for ch in range(n_ch):
                    out[p0 + x, ch] = row[x, ch]
    return out, dnum, acc_a
