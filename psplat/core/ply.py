"""Standard 3DGS PLY export (the layout 3DGS viewers read), plus optional extra properties.

Written by hand: it is a header and one binary little-endian table, not worth a dependency.
Extra per-Gaussian properties (e.g. `semantic_class`, `instance_query`) let a scene be filtered
by object in any PLY tool.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor

SH_C0 = 0.28209479177387814  # zeroth spherical-harmonic constant: rgb = 0.5 + C0 * f_dc


def write_gaussian_ply(path: str | Path, means: Tensor, scales: Tensor, quats: Tensor,
                       opacities: Tensor, colors: Tensor, extra: dict[str, Tensor] | None = None,
                       normals: Tensor | None = None) -> None:
    """means [N,3], scales [N,3] (activated), quats [N,4] wxyz, opacities [N] in (0,1), colors [N,3] in [0,1].

    Stored as 3DGS does: log-scales, logit-opacities, SH DC colour.
    """
    n = means.shape[0]
    eps = 1e-6
    cols: dict[str, np.ndarray] = {}

    def put(prefix: str, t: Tensor, names=None):
        a = t.detach().cpu().float().numpy().reshape(n, -1)
        for j in range(a.shape[1]):
            cols[names[j] if names else f"{prefix}_{j}"] = a[:, j]

    put("", means, ["x", "y", "z"])
    put("", normals if normals is not None else torch.zeros(n, 3), ["nx", "ny", "nz"])
    put("f_dc", (colors - 0.5) / SH_C0)
    put("", torch.logit(opacities.clamp(eps, 1 - eps))[:, None], ["opacity"])
    put("scale", torch.log(scales.clamp_min(1e-12)))
    put("rot", quats)
    props = [(k, "f4") for k in cols]
    for k, v in (extra or {}).items():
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
