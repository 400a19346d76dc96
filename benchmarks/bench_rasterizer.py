"""Benchmark the torch rasterizer on a room-like scene (2 CPU threads).

    python benchmarks/bench_rasterizer.py              # both cases, each in a fresh process
    python benchmarks/bench_rasterizer.py --case 20000 160 120 48

Each case runs in its own subprocess so ru_maxrss is that case's peak resident memory
(torch's import baseline included; printed separately so the delta is visible).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from psplat.cameras import Camera  # noqa: E402
from psplat.rasterizers import make_rasterizer  # noqa: E402

# Room box in camera coordinates (OpenCV: x right, y down, z forward), metres.
ROOM = {"x": (-2.5, 2.5), "y": (-1.2, 1.5), "z": (-1.0, 5.0)}
TABLE = {"y": 0.7, "x": (-0.6, 0.6), "z": (1.5, 2.5)}  # a table top in front of the camera


def make_camera(width: int, height: int) -> Camera:
    f = 0.875 * width  # ~60 degree horizontal FoV
    K = torch.tensor([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])
    return Camera(torch.eye(4), K, width, height)


def _ray_hits(dirs: torch.Tensor) -> torch.Tensor:
    """dirs [R, 3] from the origin -> first hit distance on the room walls or table [R]."""
    t = torch.full(dirs.shape[:1], math.inf)
    for axis, name in enumerate("xyz"):
        for bound in ROOM[name]:
            ti = bound / dirs[:, axis]
            t = torch.where(ti > 0, torch.minimum(t, ti), t)
    tt = TABLE["y"] / dirs[:, 1]
    hit = tt[:, None] * dirs
    on_table = ((tt > 0) & (hit[:, 0] > TABLE["x"][0]) & (hit[:, 0] < TABLE["x"][1])
                & (hit[:, 2] > TABLE["z"][0]) & (hit[:, 2] < TABLE["z"][1]))
    return torch.where(on_table, torch.minimum(t, tt), t)


def make_room_scene(n: int, camera: Camera, seed: int = 0, visible_fraction: float = 0.8):
    """Gaussians on the surfaces of a room: most cast from random pixels (screen-uniform, so
    the image is covered), the rest anywhere on the walls (many culled: behind/outside)."""
    gen = torch.Generator().manual_seed(seed)
    n_vis = int(n * visible_fraction)
    uv = torch.rand(n_vis, 2, generator=gen) * torch.tensor([camera.width, camera.height])
    dirs = torch.cat([(uv - camera.K[:2, 2]) / camera.K[[0, 1], [0, 1]],
                      torch.ones(n_vis, 1)], dim=1)
    seen = dirs * _ray_hits(dirs)[:, None]
    rest = torch.rand(n - n_vis, 3, generator=gen)
    lo = torch.tensor([ROOM[a][0] for a in "xyz"])
    hi = torch.tensor([ROOM[a][1] for a in "xyz"])
    rest = lo + rest * (hi - lo)
    wall_axis = torch.randint(0, 3, (n - n_vis,), generator=gen)
    wall_side = torch.randint(0, 2, (n - n_vis,), generator=gen).bool()
    snap = torch.where(wall_side, hi[wall_axis], lo[wall_axis])
    rest[torch.arange(n - n_vis), wall_axis] = snap
    means = torch.cat([seen, rest])
    quats = torch.randn(n, 4, generator=gen)
    scales = torch.exp(torch.empty(n, 3).uniform_(math.log(0.01), math.log(0.03), generator=gen))
    opacities = torch.empty(n).uniform_(0.3, 1.0, generator=gen)
    return means, quats, scales, opacities


def _step(rast, scene, camera, feats, backward: bool) -> float:
    t0 = time.perf_counter()
    proj = rast.project(*scene, camera)
    out = rast.render(proj, feats[proj.ids])
    if backward:
        loss = out.channels.square().mean() + out.depth.mean() + out.alpha.mean()
        loss.backward()
    return (time.perf_counter() - t0) * 1e3


def _step_three_renders(rast, scene, camera, feats) -> float:
    """A training-like step: one projection, RGB + 16-ch semantic + C-ch instance renders."""
    t0 = time.perf_counter()
    proj = rast.project(*scene, camera)
    f = feats[proj.ids]
    outs = [rast.render(proj, f[:, :3]), rast.render(proj, f[:, :16]), rast.render(proj, f)]
    sum(o.channels.square().mean() for o in outs).add(outs[0].depth.mean()).backward()
    return (time.perf_counter() - t0) * 1e3


def run_case(n: int, width: int, height: int, channels: int, repeats: int) -> dict:
    torch.set_num_threads(2)
    rss_start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    camera = make_camera(width, height)
    means, quats, scales, opacities = make_room_scene(n, camera)
    params = [t.clone().requires_grad_(True) for t in (means, quats, scales, opacities)]
    feats = torch.randn(n, channels, requires_grad=True)
    rast = make_rasterizer("torch")
    with torch.no_grad():
        proj = rast.project(*params, camera)
        out = rast.render(proj, feats[proj.ids])
        frags = rast.fragments(proj).count
    fwd, both, three = [], [], []
    for i in range(repeats + 1):  # first iteration is warm-up
        with torch.no_grad():
            t_f = _step(rast, params, camera, feats, backward=False)
        t_b = _step(rast, params, camera, feats, backward=True)
        t_3 = _step_three_renders(rast, params, camera, feats)
        for p in params + [feats]:
            p.grad = None
        if i:
            fwd.append(t_f)
            both.append(t_b)
            three.append(t_3)
    return {
        "N": n, "visible": proj.num_visible, "fragments": frags, "W": width, "H": height,
        "C": channels, "mean_alpha": float(out.alpha.mean()),
        "fwd_median_ms": statistics.median(fwd), "fwd_min_ms": min(fwd),
        "fwdbwd_median_ms": statistics.median(both), "fwdbwd_min_ms": min(both),
        "three_median_ms": statistics.median(three), "three_min_ms": min(three),
        "rss_start_mb": rss_start,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _print(r: dict) -> None:
    print(f"N={r['N']} (visible {r['visible']}, fragments {r['fragments']}) "
          f"{r['W']}x{r['H']} C={r['C']} mean alpha {r['mean_alpha']:.3f}\n"
          f"  forward      median {r['fwd_median_ms']:7.1f} ms  min {r['fwd_min_ms']:7.1f} ms\n"
          f"  forward+bwd  median {r['fwdbwd_median_ms']:7.1f} ms  "
          f"min {r['fwdbwd_min_ms']:7.1f} ms\n"
          f"  1 projection + 3 renders (3/16/{r['C']} ch) fwd+bwd  median "
          f"{r['three_median_ms']:7.1f} ms  min {r['three_min_ms']:7.1f} ms\n"
          f"  peak RSS {r['peak_rss_mb']:.0f} MB (process start {r['rss_start_mb']:.0f} MB, "
          f"delta {r['peak_rss_mb'] - r['rss_start_mb']:.0f} MB)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", type=int, nargs=4, metavar=("N", "W", "H", "C"))
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--json", action="store_true", help="print the case result as JSON")
    args = ap.parse_args()
    if args.case:
        r = run_case(*args.case, repeats=args.repeats)
        if args.json:
            print(json.dumps(r))
        else:
            _print(r)
        return
    cases = [((20000, 160, 120, 48), args.repeats, "target: fwd+bwd <= 200 ms, RSS <= 1 GB"),
             ((100000, 320, 240, 64), max(2, args.repeats // 4), "memory case")]
    for case, repeats, label in cases:
        print(f"# {label}")
        res = subprocess.run([sys.executable, __file__, "--case", *map(str, case),
                              "--repeats", str(repeats), "--json"],
                             capture_output=True, text=True, check=True)
        _print(json.loads(res.stdout.strip().splitlines()[-1]))


if __name__ == "__main__":
    main()
