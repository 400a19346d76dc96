"""numba kernels of the EWA projection (numba_ewa.EWAProject): world -> camera, the clamped
perspective Jacobian, the 2D covariance J W R S S^T R^T W^T J^T + eps2d I, its conic, the
3-sigma radii and the visibility test, per Gaussian, and the hand-written backward of the
differentiable outputs (means2d, conics, depths) to means, quats and scales.

Hand-written because no library projects Gaussians on the CPU in compiled code; the rules
are torch_3dgs.ewa_project / conics_from_cov / footprint_radii / visible_mask (the reference,
which tests/rasterizers/test_numba_projection.py compares this with).  Arithmetic in float64
whatever the input dtype (results are rounded once, at the end).  Imported only through
numba_ewa, so importing psplat never needs numba; module-level for numba's on-disk cache.

c (float64): fx, fy, cx, cy, lim_x_pos, lim_x_neg, lim_y_pos, lim_y_neg, near, far, eps2d,
width, height.
"""

import math

import numba
import numpy as np

njit = numba.njit(cache=True, nogil=True)


@njit
def _rotmat(qw, qx, qy, qz):
    """Normalised wxyz quaternion -> the 9 entries of its rotation matrix (row-major)."""
    return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
            2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))


@njit
def _camera_frame(i, means, quats, scales, view, c):
    """-> (x, y, z camera point, normalised quaternion and its norm, M = W R S [3x3],
    Sigma = M M^T [3x3]) of Gaussian i."""
    mx, my, mz = float(means[i, 0]), float(means[i, 1]), float(means[i, 2])
    x = view[0, 0] * mx + view[0, 1] * my + view[0, 2] * mz + view[0, 3]
    y = view[1, 0] * mx + view[1, 1] * my + view[1, 2] * mz + view[1, 3]
    z = view[2, 0] * mx + view[2, 1] * my + view[2, 2] * mz + view[2, 3]
    qw, qx, qy, qz = float(quats[i, 0]), float(quats[i, 1]), float(quats[i, 2]), float(quats[i, 3])
    qn = max(math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz), 1e-12)  # F.normalize's eps
    qw, qx, qy, qz = qw / qn, qx / qn, qy / qn, qz / qn
    r = _rotmat(qw, qx, qy, qz)
    s = (float(scales[i, 0]), float(scales[i, 1]), float(scales[i, 2]))
    m = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            m[a, b] = (view[a, 0] * r[b] + view[a, 1] * r[3 + b] + view[a, 2] * r[6 + b]) * s[b]
    sig = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            sig[a, b] = m[a, 0] * m[b, 0] + m[a, 1] * m[b, 1] + m[a, 2] * m[b, 2]
    return x, y, z, qw, qx, qy, qz, qn, r, s, m, sig


@njit
def _jacobian(x, y, z, c):
    """-> rz = 1/z, tx, ty (clamped to the FoV margin), and whether each was clamped."""
    rz = 1.0 / z
    ux, uy = x * rz, y * rz
    cx_ = min(max(ux, -c[5]), c[4])
    cy_ = min(max(uy, -c[7]), c[6])
    return rz, z * cx_, z * cy_, cx_ != ux, cy_ != uy, cx_, cy_


@njit
def _cov2d(j0, j2, j4, j5, sig, eps):
    """J = [[j0, 0, j2], [0, j4, j5]] -> (a, b, c) of J Sigma J^T + eps I."""
    a = j0 * (j0 * sig[0, 0] + j2 * sig[0, 2]) + j2 * (j0 * sig[2, 0] + j2 * sig[2, 2]) + eps
    b = j0 * (j4 * sig[0, 1] + j5 * sig[0, 2]) + j2 * (j4 * sig[2, 1] + j5 * sig[2, 2])
    cc = j4 * (j4 * sig[1, 1] + j5 * sig[1, 2]) + j5 * (j4 * sig[2, 1] + j5 * sig[2, 2]) + eps
    return a, b, cc


@numba.njit(cache=True, nogil=True, parallel=True)
def project_forward(means, quats, scales, view, c):
    """-> means2d [N, 2], conics [N, 3], depths [N] (means' dtype), radii [N, 2] int32 and
    visible [N] bool, for every Gaussian (the caller keeps the visible ones)."""
    n = means.shape[0]
    means2d = np.zeros((n, 2), dtype=means.dtype)
    conics = np.zeros((n, 3), dtype=means.dtype)
    depths = np.empty(n, dtype=means.dtype)
    radii = np.zeros((n, 2), dtype=np.int32)
    visible = np.zeros(n, dtype=np.bool_)
    for i in numba.prange(n):
        x, y, z, _, _, _, _, _, _, _, _, sig = _camera_frame(i, means, quats, scales, view, c)
        depths[i] = z
        if not (z > c[8] and z < c[9]):
            continue
        rz, tx, ty, _, _, _, _ = _jacobian(x, y, z, c)
        j0, j2 = c[0] * rz, -c[0] * tx * rz * rz
        j4, j5 = c[1] * rz, -c[1] * ty * rz * rz
        a, b, cc = _cov2d(j0, j2, j4, j5, sig, c[10])
        det = a * cc - b * b
        px = x / z * c[0] + c[2]
        py = y / z * c[1] + c[3]
        rx = min(math.ceil(3.0 * math.sqrt(max(a, 0.0))), 2.0 ** 30)
        ry = min(math.ceil(3.0 * math.sqrt(max(cc, 0.0))), 2.0 ** 30)
        if not (det > 0 and px + rx > 0 and px - rx < c[11] and py + ry > 0
                and py - ry < c[12]):
            continue
        visible[i] = True
        means2d[i, 0], means2d[i, 1] = px, py
        conics[i, 0], conics[i, 1], conics[i, 2] = cc / det, -b / det, a / det
        radii[i, 0], radii[i, 1] = int(rx), int(ry)
    return means2d, conics, depths, radii, visible


@numba.njit(cache=True, nogil=True, parallel=True)
def project_backward(means, quats, scales, view, c, ids, g_m2d, g_con, g_z):
    """Gradients of (means2d, conics, depths)[ids] -> (means [N, 3], quats [N, 4],
    scales [N, 3]) in float64; zero for Gaussians not in ids (culled)."""
    n = means.shape[0]
    g_means = np.zeros((n, 3))
    g_quats = np.zeros((n, 4))
    g_scales = np.zeros((n, 3))
    for k in numba.prange(ids.shape[0]):
        i = ids[k]
        x, y, z, qw, qx, qy, qz, qn, r, s, m, sig = _camera_frame(i, means, quats, scales,
                                                                   view, c)
        rz, tx, ty, clx, cly, ux, uy = _jacobian(x, y, z, c)
        fx, fy = c[0], c[1]
        j0, j2 = fx * rz, -fx * tx * rz * rz
        j4, j5 = fy * rz, -fy * ty * rz * rz
        a, b, cc = _cov2d(j0, j2, j4, j5, sig, c[10])
        det = a * cc - b * b
        # conic (A, B, C) = (c, -b, a) / det  ->  (a, b, c) of the 2D covariance
        gA, gB, gC = float(g_con[k, 0]), float(g_con[k, 1]), float(g_con[k, 2])
        d2 = det * det
        ga = (-gA * cc * cc + gB * b * cc - gC * b * b) / d2
        gb = (2.0 * gA * b * cc - gB * (a * cc + b * b) + 2.0 * gC * a * b) / d2
        gc = (-gA * b * b + gB * a * b - gC * a * a) / d2
        # (a, b, c) = (J0 S J0^T, J0 S J1^T, J1 S J1^T) with J0 = (j0, 0, j2), J1 = (0, j4, j5)
        J0 = (j0, 0.0, j2)
        J1 = (0.0, j4, j5)
        sj0 = np.empty(3)
        sj1 = np.empty(3)
        for p in range(3):
            sj0[p] = sig[p, 0] * J0[0] + sig[p, 2] * J0[2]
            sj1[p] = sig[p, 1] * J1[1] + sig[p, 2] * J1[2]
        gJ0 = np.empty(3)
        gJ1 = np.empty(3)
        for p in range(3):
            gJ0[p] = 2.0 * ga * sj0[p] + gb * sj1[p]
            gJ1[p] = gb * sj0[p] + 2.0 * gc * sj1[p]
        # dL/dSigma (symmetrised) = ga J0 J0^T + gb (J0 J1^T + J1 J0^T) / 2 + gc J1 J1^T;
        # Sigma = M M^T -> dL/dM = 2 sym(G) M
        gm = np.empty((3, 3))
        for p in range(3):
            for q in range(3):
                acc = 0.0
                for t in range(3):
                    gs = (2.0 * ga * J0[p] * J0[t] + gb * (J0[p] * J1[t] + J1[p] * J0[t])
                          + 2.0 * gc * J1[p] * J1[t])
                    acc += gs * m[t, q]
                gm[p, q] = acc
        # M = W R S: dL/dR = W^T gm S, dL/ds_b = sum_a (W R)[a, b] gm[a, b]
        g_r = np.empty(9)
        for p in range(3):
            for q in range(3):
                g_r[3 * p + q] = (view[0, p] * gm[0, q] + view[1, p] * gm[1, q]
                                  + view[2, p] * gm[2, q]) * s[q]
        for q in range(3):
            acc = 0.0
            for p in range(3):
                wr = view[p, 0] * r[q] + view[p, 1] * r[3 + q] + view[p, 2] * r[6 + q]
                acc += wr * gm[p, q]
            g_scales[i, q] = acc
        # rotation matrix of the normalised quaternion -> its (w, x, y, z)
        G = g_r
        gw = 2.0 * (-qz * G[1] + qy * G[2] + qz * G[3] - qx * G[5] - qy * G[6] + qx * G[7])
        gx = 2.0 * (qy * G[1] + qz * G[2] + qy * G[3] - 2.0 * qx * G[4] - qw * G[5]
                    + qz * G[6] + qw * G[7] - 2.0 * qx * G[8])
        gy = 2.0 * (-2.0 * qy * G[0] + qx * G[1] + qw * G[2] + qx * G[3] + qz * G[5]
                    - qw * G[6] + qz * G[7] - 2.0 * qy * G[8])
        gz = 2.0 * (-2.0 * qz * G[0] - qw * G[1] + qx * G[2] + qw * G[3] - 2.0 * qz * G[4]
                    + qy * G[5] + qx * G[6] + qy * G[7])
        dot = qw * gw + qx * gx + qy * gy + qz * gz  # q / |q|: remove the radial part
        g_quats[i, 0] = (gw - qw * dot) / qn
        g_quats[i, 1] = (gx - qx * dot) / qn
        g_quats[i, 2] = (gy - qy * dot) / qn
        g_quats[i, 3] = (gz - qz * dot) / qn
        # Jacobian entries -> camera point: j0 = fx rz, j2 = -fx tx rz^2, same for y
        g_rz = gJ0[0] * fx + gJ0[2] * (-2.0 * fx * tx * rz) + gJ1[1] * fy \
            + gJ1[2] * (-2.0 * fy * ty * rz)
        g_tx = gJ0[2] * (-fx * rz * rz)
        g_ty = gJ1[2] * (-fy * rz * rz)
        gpx, gpy = 0.0, 0.0
        gpz = g_rz * (-rz * rz) + float(g_z[k])
        if clx:  # tx = z * clamped constant
            gpz += g_tx * ux
        else:  # tx = z * (x / z) = x
            gpx += g_tx
        if cly:
            gpz += g_ty * uy
        else:
            gpy += g_ty
        # means2d = (x / z * fx + cx, y / z * fy + cy)
        gmx, gmy = float(g_m2d[k, 0]), float(g_m2d[k, 1])
        gpx += gmx * fx * rz
        gpy += gmy * fy * rz
        gpz -= (gmx * fx * x + gmy * fy * y) * rz * rz
        # p = W m + t
        for q in range(3):
            g_means[i, q] = view[0, q] * gpx + view[1, q] * gpy + view[2, q] * gpz
    return g_means, g_quats, g_scales
