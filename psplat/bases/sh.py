"""Spherical-harmonics colour in gsplat's (and 3DGS's) convention, evaluated in torch (CPU or GPU).

Basis: the real SH of degrees 0..3 with gsplat's ordering and signs (coefficient k of band l is
at index l^2 + m + l, Y_1 = (-C1 y, C1 z, -C1 x), ...), evaluated at the unit direction from
the camera centre to the Gaussian (`means - campos`, as gsplat's `rasterization` does).

Hand-written because gsplat's public `spherical_harmonics` is a CUDA kernel; its torch
reference (`gsplat.cuda._torch_impl._spherical_harmonics`) is private API, so it serves as the
test oracle (tests/bases/test_sh.py) rather than as the implementation.

Parametrisation: the degree-0 term stays psplat's sigmoid colour (`colors`, so SH degree 0 is
exactly the old view-independent model), and the higher bands are `sh_rest` [N, K-1, 3],
K = (degree+1)^2, added to it:

    rgb(d) = clamp(sigmoid(colors) + sum_{k>=1} B_k(d) sh_rest[k-1], 0, 1)

which is gsplat's `clamp(sum_k B_k(d) c_k + 0.5)` with c_0 = (sigmoid(colors) - 0.5) / C0
(`to_gsplat_coeffs`), so a scene exports to 3DGS PLY (f_dc, f_rest) without refitting.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

SH_C0 = 0.28209479177387814  # 1 / (2 sqrt(pi))
MAX_SH_DEGREE = 3


def num_sh_coeffs(degree: int) -> int:
    """(degree + 1)^2 basis functions up to `degree`."""
    if not 0 <= degree <= MAX_SH_DEGREE:
        raise ValueError(f"sh_degree must be in 0..{MAX_SH_DEGREE}, got {degree}")
    return (degree + 1) ** 2


def sh_basis(degree: int, dirs: Tensor) -> Tensor:
    """dirs [..., 3] (any length) -> [..., (degree+1)^2] real SH basis values (gsplat's order)."""
    n = num_sh_coeffs(degree)
    x, y, z = F.normalize(dirs, dim=-1).unbind(-1)
    out = [torch.full_like(x, SH_C0)]
    if degree >= 1:
        c1 = 0.4886025119029199  # sqrt(3 / (4 pi))
        out += [-c1 * y, c1 * z, -c1 * x]
    if degree >= 2:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        out += [1.0925484305920792 * xy, -1.0925484305920792 * yz,
                0.31539156525252005 * (2 * zz - xx - yy),
                -1.0925484305920792 * xz, 0.5462742152960396 * (xx - yy)]
    if degree >= 3:
        out += [-0.5900435899266435 * y * (3 * xx - yy), 2.890611442640554 * xy * z,
                -0.4570457994644658 * y * (4 * zz - xx - yy),
                0.3731763325901154 * z * (2 * zz - 3 * xx - 3 * yy),
                -0.4570457994644658 * x * (4 * zz - xx - yy),
                1.445305721320277 * z * (xx - yy), -0.5900435899266435 * x * (xx - 3 * yy)]
    basis = torch.stack(out, dim=-1)
    assert basis.shape[-1] == n
    return basis


def camera_center(viewmat: Tensor) -> Tensor:
    """[4, 4] world -> camera -> [3] camera centre in world coordinates (-R^T t)."""
    return -viewmat[:3, :3].T @ viewmat[:3, 3]


def sh_colors(base_rgb: Tensor, sh_rest: Tensor, means: Tensor, campos: Tensor) -> Tensor:
    """View-dependent colour.

    base_rgb [M, 3] in [0, 1] (the degree-0 colour), sh_rest [M, K-1, 3], means [M, 3],
    campos [3] -> [M, 3] in [0, 1].
    """
    k = sh_rest.shape[1] + 1
    degree = int(round(k ** 0.5)) - 1
    if (degree + 1) ** 2 != k:
        raise ValueError(f"sh_rest has {k - 1} coefficients per colour; expected (degree+1)^2 - 1")
    basis = sh_basis(degree, means - campos)[:, 1:]  # [M, K-1]
    return (base_rgb + (basis[:, :, None] * sh_rest).sum(1)).clamp(0.0, 1.0)


def to_gsplat_coeffs(base_rgb: Tensor, sh_rest: Tensor) -> Tensor:
    """-> [N, K, 3] coefficients for gsplat / 3DGS (`rasterization(colors=..., sh_degree=...)`)."""
    return torch.cat([((base_rgb - 0.5) / SH_C0)[:, None], sh_rest], dim=1)
