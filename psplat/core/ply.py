"""Standard 3DGS PLY export (the layout 3DGS viewers read), plus per-Gaussian label properties.

One binary little-endian vertex table, properties in the order of the original 3DGS
`save_ply` and gsplat's `export_splats(format="ply")`:

    x y z                 centre
    nx ny nz              normal (0 in 3DGS; viewers ignore it)
    f_dc_0..2             SH band 0 per channel: rgb = 0.5 + SH_C0 * f_dc
    f_rest_0..3(K-1)-1    SH bands 1..degree, channel-major: f_rest_{c*(K-1) + k-1} is coefficient
                          k (gsplat/3DGS order, K = (degree+1)^2) of channel c (R, G, B); absent at degree 0
    opacity               logit of the opacity
    scale_0..2            log of the scales
    rot_0..3              unit quaternion w x y z
    <extra>               int32 labels (class_id, instance_id, ...), after the standard ones

so SuperSplat, the 3DGS SIBR viewer and gsplat-based tools read the colours and shapes, and a
PLY tool (plyfile, Open3D's tensor API, CloudCompare) can filter Gaussians by label.  Written by
hand: a header and one table, not worth a runtime dependency (tests read it back with plyfile).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

SH_C0 = 0.28209479177387814  # zeroth spherical-harmonic constant: rgb = 0.5 + C0 * f_dc
# What every 3DGS viewer needs (SuperSplat refuses a PLY without one of these).
REQUIRED_PROPERTIES = ("x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
                       "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3")


def sh_rest_columns(sh_rest: Tensor) -> Tensor:
    """[N, K-1, 3] higher SH bands (gsplat's shN) -> [N, 3(K-1)] in f_rest order (channel-major)."""
    return sh_rest.transpose(1, 2).reshape(sh_rest.shape[0], 3 * sh_rest.shape[1])


def write_gaussian_ply(path: str | Path, means: Tensor, scales: Tensor, quats: Tensor,
                       opacities: Tensor, colors: Tensor, extra: dict[str, Tensor] | None = None,
                       normals: Tensor | None = None, sh_rest: Tensor | None = None) -> None:
    """means [N,3], scales [N,3] (activated), quats [N,4] wxyz, opacities [N] in (0,1), colors [N,3]
    in [0,1] (the degree-0 colour), sh_rest [N,K-1,3] bands 1.. (psplat's = gsplat's coefficients)
    or None, extra {name: [N] integer labels}.

    Stored as 3DGS does: log-scales, logit-opacities, SH DC colour, f_rest channel-major.
    """
    n = means.shape[0]
    eps = 1e-6
    cols: dict[str, np.ndarray] = {}

    def put(prefix: str, t: Tensor, names=None):
        a = t.detach().cpu().float().numpy()
        a = a.reshape(n, math.prod(a.shape[1:]))  # not (n, -1): ambiguous for an empty PLY (n = 0)
        for j in range(a.shape[1]):
            cols[names[j] if names else f"{prefix}_{j}"] = a[:, j]

    put("", means, ["x", "y", "z"])
    put("", normals if normals is not None else torch.zeros(n, 3), ["nx", "ny", "nz"])
    put("f_dc", (colors - 0.5) / SH_C0)
    if sh_rest is not None and sh_rest.shape[1] > 0:
        put("f_rest", sh_rest_columns(sh_rest))
    put("", torch.logit(opacities.clamp(eps, 1 - eps))[:, None], ["opacity"])
    put("scale", torch.log(scales.clamp_min(1e-12)))
    put("rot", quats)
    props = [(k, "f4") for k in cols]
    for k, v in (extra or {}).items():
        if k in cols:
            raise ValueError(f"extra PLY property {k!r} clashes with a standard 3DGS property")
        cols[k] = v.detach().cpu().numpy().reshape(n).astype(np.int32)
        props.append((k, "i4"))
    table = np.empty(n, dtype=[(k, "<" + t) for k, t in props])
    for k, _ in props:
        table[k] = cols[k]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property {'float' if t == 'f4' else 'int'} {k}" for k, t in props]
    header += ["end_header"]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(table.tobytes())


def read_gaussian_ply(path: str | Path) -> dict[str, np.ndarray]:
    """Read back a PLY written by `write_gaussian_ply` (float and int properties)."""
    raw = Path(path).read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    lines = raw[:end].decode("ascii").splitlines()
    n = int(next(l for l in lines if l.startswith("element vertex")).split()[-1])
    dtype = [(l.split()[2], "<f4" if l.split()[1] == "float" else "<i4")
             for l in lines if l.startswith("property")]
    table = np.frombuffer(raw[end:], dtype=dtype, count=n)
    return {k: table[k].copy() for k, _ in dtype}


def sh_rest_of(ply: dict[str, np.ndarray]) -> np.ndarray:
    """The f_rest_* columns of a read PLY -> [N, K-1, 3] (gsplat's shN order); [N, 0, 3] without."""
    names = sorted((k for k in ply if k.startswith("f_rest_")), key=lambda k: int(k.rsplit("_", 1)[1]))
    n = len(ply["x"])
    if len(names) % 3:
        raise ValueError(f"{len(names)} f_rest_* properties: expected 3 per SH coefficient")
    flat = np.stack([ply[k] for k in names], 1) if names else np.zeros((n, 0), np.float32)
    return flat.reshape(n, 3, len(names) // 3).transpose(0, 2, 1)
