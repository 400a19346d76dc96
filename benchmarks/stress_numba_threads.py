"""Stress the compiled (numba) rasterizer kernels on several threads until they fail or a
budget ends, and say how often a job crashed (issue 33: default jobs on 2 threads died with
SIGSEGV inside the `blend` kernel).  Not a timed test: a reproducer.

    python benchmarks/stress_numba_threads.py --threads 2 --jobs 20 --budget-s 900
    python benchmarks/stress_numba_threads.py --threads 2 --layer omp     # one layer forced
    python benchmarks/stress_numba_threads.py --threads 2 --viewer-thread  # a second caller

Each job is its own subprocess (a crash kills only that job, and its signal is counted), a
training-like loop over random scenes: the projection, the fragment list, the blend with
its backward, the warp term's grad render of a neighbour view, and the no-grad direct
render; scene size (N Gaussians), image size, channel count and dtype drawn anew every few
steps, the thread count (torch's and the kernels', PSPLAT_NUMBA_THREADS) as asked; after
each small scene's step, a burst of direct calls of every kernel with 1 to threads+1 parts
(--burst: many launches a second, where a training job makes ~50).  A job ends after
--calls compiled-kernel calls (default: what one default training job makes, 1500 steps x
10) or on a crash.  faulthandler prints a crashed job's stack to its stderr, kept under
--log-dir.  On a busy 2-core machine a job of 15k calls takes 1-8 minutes.

Prints one JSON line per job and a summary: jobs, crashed, signals, kernel calls in all,
threading layer and OpenMP runtimes each job had loaded.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# One default training job (1500 steps) makes about this many compiled calls: a 50-step
# default job, every call counted, made 10 per step (2 projections and their backwards, 2
# lists, 2 blends and their backwards: the step's view and the warp term's neighbour).
DEFAULT_JOB_CALLS = 15000


# ------------------------------------------------------------------------------ the child

def _camera(width: int, height: int, yaw: float, shift: float):
    import torch

    try:  # the camera module's home moved during a refactor; either place works
        from psplat.core.cameras import Camera
    except ImportError:
        from psplat.cameras import Camera
    c, s = math.cos(yaw), math.sin(yaw)
    view = torch.eye(4)
    view[:3, :3] = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    view[0, 3] = shift
    f = 0.875 * width
    K = torch.tensor([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])
    return Camera(view, K, width, height)


def _scene(gen, n: int, channels: int, dtype):
    import torch

    means = torch.randn(n, 3, generator=gen) * torch.tensor([1.2, 0.9, 0.8]) \
        + torch.tensor([0.0, 0.0, 3.0])
    quats = torch.randn(n, 4, generator=gen)
    # log-uniform sizes from sub-pixel to a quarter of the frame: long pixel lists and
    # boxes clipped at every border
    scales = torch.exp(torch.empty(n, 3).uniform_(math.log(0.003), math.log(0.4),
                                                  generator=gen))
    opac = torch.empty(n).uniform_(0.02, 1.0, generator=gen)
    feats = torch.randn(n, channels, generator=gen)
    return [t.to(dtype).requires_grad_(True) for t in (means, quats, scales, opac, feats)]


def _kernel_burst(rast, repeats: int):
    """-> burst(proj, feats): every compiled kernel called `repeats` times on one
    Projection's inputs, as the wrappers call them (thread count set by numba_ewa._threads
    first, per call), with the part count drawn from 1..threads+1 (more parts than threads
    too): thousands of launches a second where the training loop makes ~50."""
    import numpy as np
    import torch

    from psplat.rasterizers import numba_ewa

    mod = sys.modules[type(rast).__module__]  # the rasterizer's module, wherever it lives
    k = numba_ewa._kernels()
    rng = np.random.default_rng(0)

    def burst(proj, feats):
        if repeats <= 0:
            return
        cam = proj.camera
        w, h = cam.width, cam.height
        with torch.no_grad():
            params = mod._pack_params(proj).detach()
            frags = rast.fragments(proj)
            boxes, lim2 = mod._pixel_boxes(params, w, h)
            order = numba_ewa._np(mod.depth_ranks(proj.depths)[1])
            limit = numba_ewa._np(mod._candidate_limit(lim2))
        prm = numba_ewa._np(params)
        crow, gid, alpha = (numba_ewa._np(t) for t in (frags.crow, frags.gid, frags.alpha))
        box = [numba_ewa._np(b) for b in (boxes.x0, boxes.y0, boxes.bw, boxes.bh)]
        consts = np.array([0.5, 9.0, 1 / 255, 0.99, 2.0, 0.0], dtype=prm.dtype)
        xs, ys = numba_ewa._centres(w, h, prm.dtype)
        f = numba_ewa._np(feats).astype(prm.dtype)
        z = numba_ewa._np(proj.depths).astype(prm.dtype)
        n_pix = w * h
        g = (rng.standard_normal((n_pix, f.shape[1])).astype(f.dtype),
             rng.standard_normal(n_pix), rng.standard_normal(n_pix))
        max_len = max(int(np.diff(crow).max()), 1)
        top = torch.get_num_threads() + 1
        for _ in range(repeats):
            numba_ewa._threads(h)
            parts = int(rng.integers(1, top + 1))
            k[0](prm, order, *box, limit, consts, np.log(1e-4), xs, ys, parts)
            k[1](crow, gid, alpha, f, z, w, parts)
            k[2](prm, crow, gid, alpha, xs, ys, f, z, prm.dtype.type(0.99), *g, parts, max_len)
            k[3](prm, order, *box, limit, consts, 1e-4, xs, ys, f, z, parts)
            k[6](prm, crow, gid, xs, ys, prm.dtype.type(0.99), parts)

    return burst


def child(args) -> None:
    import faulthandler

    faulthandler.enable()  # a SIGSEGV prints every Python thread's stack first
    import psplat  # noqa: F401  (before torch: its OpenMP wait policy)
    import torch

    from psplat.rasterizers import TorchRasterizer, numba_ewa

    torch.set_num_threads(args.threads)
    calls = [0]
    compiled = numba_ewa._kernels()

    def counted(fn):
        def call(*a):
            calls[0] += 1
            return fn(*a)
        return call

    wrapped = tuple(counted(fn) for fn in compiled)
    numba_ewa._kernels = lambda: wrapped  # count every compiled call the wrappers make

    if args.viewer_thread:  # a second Python thread rendering, as the viewer does
        import threading

        def viewer():
            g = torch.Generator().manual_seed(args.seed + 7)
            sc = [t.detach() for t in _scene(g, 3000, 3, torch.float32)]
            cam = _camera(96, 64, 0.1, 0.0)
            rast = TorchRasterizer(kernel="numba")
            while True:
                with torch.no_grad():
                    proj = rast.project(*sc[:4], cam)
                    rast.render(proj, sc[4].index_select(0, proj.ids))

        threading.Thread(target=viewer, daemon=True).start()

    gen = torch.Generator().manual_seed(args.seed)
    rast = TorchRasterizer(kernel="numba")
    burst = _kernel_burst(rast, args.burst)
    # Mostly small scenes and frames: many more kernel launches (and thread hand-offs) per
    # second than a training job makes; one scene in `big_every` has the default job's size
    # or more.  Odd and one-pixel-wide frames: rows fewer than threads, boxes clipped.
    big = [(640, 480), (320, 240), (160, 120)]
    small = [(64, 48), (37, 53), (96, 1), (1, 40), (17, 5), (160, 120)]
    step = 0
    t0 = time.perf_counter()
    while calls[0] < args.calls:
        if step % 5 == 0:  # a new scene, as densification changes N
            is_big = (step // 5) % args.big_every == 0
            hi = args.max_n if is_big else 3000
            n = int(math.exp(torch.empty(1).uniform_(math.log(20), math.log(hi),
                                                     generator=gen)))
            sizes = big if is_big else small
            width, height = sizes[int(torch.randint(len(sizes), (1,), generator=gen))]
            channels = [1, 3, 8, 20, 51, 64][int(torch.randint(6, (1,), generator=gen))]
            dtype = torch.float64 if step % 35 == 0 else torch.float32
            scene = _scene(gen, n, channels, dtype)
        yaw = float(torch.empty(1).uniform_(-0.3, 0.3, generator=gen))
        main = _camera(width, height, yaw, 0.0)
        neighbour = _camera(width, height, yaw + 0.05, 0.1)
        proj = rast.project(*scene[:4], main)
        out = rast.render(proj, scene[4].index_select(0, proj.ids))
        # the warp term: a grad render of a neighbour view's channels (EWABlend forward)
        proj_n = rast.project(*scene[:4], neighbour)
        out_n = rast.render(proj_n, scene[4].index_select(0, proj_n.ids)[:, : min(channels, 8)])
        loss = out.channels.square().mean() + out.depth.mean() + out.alpha.mean() \
            + out_n.channels.abs().mean()
        loss.backward()
        for t in scene:
            t.grad = None
        if step % 3 == 0:  # evaluation / viewer: no grad, no fragment list (render_direct)
            with torch.no_grad():
                p = rast.project(*scene[:4], main)
                rast.render(p, scene[4].index_select(0, p.ids))
        if not is_big:  # many launches of small work: the hand-offs are what is stressed
            burst(proj, scene[4].detach().index_select(0, proj.ids))
        step += 1
    import numba

    # full paths: torch's bundled libgomp and the system one share a file name
    libs = sorted({line.split()[-1] for line in open("/proc/self/maps")
                   if "libgomp" in line or "libiomp" in line or "libtbb" in line})
    print(json.dumps({"calls": calls[0], "steps": step, "seconds": time.perf_counter() - t0,
                      "layer": numba.threading_layer(), "runtimes": libs}), flush=True)


# ----------------------------------------------------------------------------- the parent

def parent(args) -> None:
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PSPLAT_NUMBA_THREADS=str(args.threads))
    if args.layer:
        env["NUMBA_THREADING_LAYER"] = args.layer
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    start = time.time()
    jobs = crashed = calls = 0
    signals: dict[str, int] = {}
    seen = set()
    while jobs < args.jobs and time.time() - start < args.budget_s:
        seed = args.seed + jobs
        cmd = [sys.executable, __file__, "--child", "--seed", str(seed), "--threads",
               str(args.threads), "--calls", str(args.calls), "--max-n", str(args.max_n),
               "--big-every", str(args.big_every), "--burst", str(args.burst)]
        if args.viewer_thread:
            cmd.append("--viewer-thread")
        left = max(10.0, args.budget_s - (time.time() - start))
        err = log_dir / f"job{seed}.err"
        with open(err, "w") as fh:
            try:
                res = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=fh,
                                     text=True, timeout=left + 60)
                rc, out = res.returncode, res.stdout
            except subprocess.TimeoutExpired:
                rc, out = None, ""
        jobs += 1
        info = {"job": seed, "rc": rc}
        if rc is not None and rc < 0:
            crashed += 1
            name = signal.Signals(-rc).name
            signals[name] = signals.get(name, 0) + 1
            info["signal"] = name
            info["stderr"] = str(err)
        elif rc == 0 and out.strip():
            info.update(json.loads(out.strip().splitlines()[-1]))
            calls += info["calls"]
            seen.add((info["layer"], tuple(info["runtimes"])))
        elif rc is not None:
            crashed += 1  # an error exit counts too: its traceback is in the log
            info["stderr"] = str(err)
        print(json.dumps(info), flush=True)
    print(json.dumps({"summary": True, "threads": args.threads, "layer_asked": args.layer,
                      "jobs": jobs, "crashed": crashed, "signals": signals,
                      "kernel_calls": calls,
                      "default_jobs_worth": round(calls / DEFAULT_JOB_CALLS, 2),
                      "layers_and_runtimes": sorted(map(list, seen)),
                      "seconds": round(time.time() - start, 1)}), flush=True)
    sys.exit(1 if crashed else 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=20)
    ap.add_argument("--budget-s", type=float, default=900.0, help="wall-clock budget")
    ap.add_argument("--calls", type=int, default=DEFAULT_JOB_CALLS,
                    help="compiled-kernel calls per job")
    ap.add_argument("--max-n", type=int, default=40000, help="largest scene (Gaussians)")
    ap.add_argument("--big-every", type=int, default=10,
                    help="one scene in this many is large (up to --max-n, >= 160x120)")
    ap.add_argument("--layer", default=None, help="NUMBA_THREADING_LAYER for the jobs")
    ap.add_argument("--viewer-thread", action="store_true",
                    help="a second Python thread renders throughout (the viewer's case)")
    ap.add_argument("--burst", type=int, default=20,
                    help="direct calls of every kernel per training-like step (0: none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--log-dir", default="/tmp/stress_numba_threads")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    child(args) if args.child else parent(args)


if __name__ == "__main__":
    main()
