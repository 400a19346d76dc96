"""Benchmark the CPU rasterizer (both kernels) and the default training step, in one run.

    python benchmarks/bench_rasterizer.py            # everything below (~5-10 min on 2 cores)
    python benchmarks/bench_rasterizer.py --quick    # fewer repeats
    python benchmarks/bench_rasterizer.py --case 20000 160 120 51 --threads 2 --kernel numba
    python benchmarks/bench_rasterizer.py --train-step --threads 1 --kernel numba
    python benchmarks/bench_rasterizer.py --train-step --steps 20 --profile   # torch.profiler

Prints, for the numba kernel and the pure-torch reference:
1. fwd+bwd of the three cases of issue 15 (20k Gaussians at 160x120 with 51 and 3 channels,
   100k at 320x240 with 51 channels), at 1 and 2 threads;
2. forward only (no grad: evaluation / viewer) at 640x480 with 40k Gaussians;
3. the default training step (`python train.py`'s configuration) broken down by phase.

Each measurement runs in its own subprocess, so ru_maxrss is that case's peak resident
memory (torch's import baseline included) and thread settings never leak.  Medians of
--repeats after one warm-up (the warm-up also loads / compiles the numba kernels).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import psplat  # noqa: E402,F401  (before torch: its OpenMP wait policy, psplat/__init__.py)
import torch  # noqa: E402

from psplat.core.cameras import Camera  # noqa: E402
from psplat.rasterizers import TorchRasterizer  # noqa: E402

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


def _set_threads(n: int) -> None:
    torch.set_num_threads(n)  # the numba kernels follow torch's setting (numba_ewa._threads)


def _median(xs: list[float]) -> float:
    return statistics.median(xs) if xs else float("nan")


def run_case(n: int, width: int, height: int, channels: int, repeats: int, threads: int,
             kernel: str, forward_only: bool) -> dict:
    """One rasterizer case: project + render (+ backward of a loss over every output)."""
    _set_threads(threads)
    rss_start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    camera = make_camera(width, height)
    scene = make_room_scene(n, camera)
    params = [t.clone().requires_grad_(not forward_only) for t in scene]
    feats = torch.randn(n, channels, requires_grad=not forward_only)
    rast = TorchRasterizer(kernel=kernel)
    times, cpu, build = [], [], []
    for i in range(repeats + 1):  # the first iteration is a warm-up
        t0, c0 = time.perf_counter(), time.process_time()
        with torch.set_grad_enabled(not forward_only):
            proj = rast.project(*params, camera)
            t1 = time.perf_counter()
            if not forward_only:  # a no-grad render may need no list (the viewer's path)
                rast.fragments(proj)
            t2 = time.perf_counter()
            out = rast.render(proj, feats.index_select(0, proj.ids))  # as the heads gather
        if not forward_only:
            (out.channels.square().mean() + out.depth.mean() + out.alpha.mean()).backward()
            for p in params + [feats]:
                p.grad = None
        if i:
            times.append((time.perf_counter() - t0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
            build.append((t2 - t1) * 1e3)
    with torch.no_grad():
        n_frags = rast.fragments(rast.project(*params, camera)).count
    return {"N": n, "visible": proj.num_visible, "fragments": n_frags, "W": width,
            "H": height, "C": channels, "threads": threads, "kernel": rast.kernel,
            "mode": "fwd" if forward_only else "fwd+bwd", "median_ms": _median(times),
            "min_ms": min(times), "cpu_median_ms": _median(cpu), "fragments_ms": _median(build),
            "mean_alpha": float(out.alpha.detach().mean()),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "rss_start_mb": rss_start}


# ----------------------------------------------------------------- training-step phases

class PhaseTimer:
    """Exclusive process CPU time per phase (all threads; robust to other processes on a
    shared machine, unlike wall time): wrapped callables push a phase; time spent in a
    nested wrapped call counts for the inner phase only."""

    def __init__(self):
        self.total = defaultdict(float)
        self.stack: list[list] = []  # [phase, start, time spent in children]

    def wrap(self, fn, phase: str):
        def timed(*args, **kwargs):
            self.stack.append([phase, time.process_time(), 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                name, t0, inner = self.stack.pop()
                dt = time.process_time() - t0
                self.total[name] += dt - inner
                if self.stack:
                    self.stack[-1][2] += dt
        return timed

    def patch(self, owner, attr: str, phase: str) -> None:
        setattr(owner, attr, self.wrap(getattr(owner, attr), phase))


WARMUP = 2  # training steps left out of the phase figures


def run_train_step(steps: int, threads: int, kernel: str, profile: bool = False) -> dict:
    """The default configuration's training loop for `steps` steps, timed by phase.

    Densification runs at steps 10, 20, ... here (in the default schedule every 100 steps
    from 300), so its cost shows; the per-step figures are medians over the last steps.
    """
    import lightning as L
    from hydra import compose, initialize_config_dir

    from psplat.train import job as prun
    from psplat.train.datamodule import SceneDataModule
    from psplat.losses import criterion, instance, warp

    conf = Path(__file__).resolve().parents[1] / "conf"
    out = tempfile.mkdtemp(prefix="bench_train_")
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[
            "logger=none", f"trainer.max_steps={steps}", "trainer.val_every=100000",
            "trainer.checkpoint_every=100000", "trainer.progress_bar=false",
            f"trainer.num_threads={threads}", f"rasterizer.for_3dgs.kernel={kernel}",
            "base.densify.refine_start_iter=10", "base.densify.refine_every=10",
            f"output_dir={out}"])
    _set_threads(threads)
    L.seed_everything(0, verbose=False)
    base, rast = prun.build_geometry(cfg)
    scene = prun.load_scene_from_config(cfg)
    module = prun.build_module(cfg, scene, base, rast)
    timer = PhaseTimer()
    r = module.rasterizer
    timer.patch(r, "project", "rasterizer: projection")
    if hasattr(r, "fragments"):
        timer.patch(r, "fragments", "rasterizer: fragment list")
    timer.patch(r, "render", "rasterizer: blend (forward)")
    for key, head in module.heads.items():
        timer.patch(head, "gaussian_channels", f"head {key}: per-Gaussian channels")
        timer.patch(head, "decode", f"head {key}: decode")
        timer.patch(head, "losses", f"head {key}: losses")
    timer.patch(instance, "hungarian_match", "instance: Hungarian matching")
    timer.patch(criterion, "rgb_loss", "rgb: L1 + SSIM")
    timer.patch(warp, "warp_loss", "warp loss")
    timer.patch(module, "manual_backward", "backward (the rest: heads, losses, glue)")
    from psplat.rasterizers import numba_ewa  # the compiled parts' own backward, split out

    timer.patch(numba_ewa.EWAProject, "backward", "backward: projection (compiled)")
    timer.patch(numba_ewa.EWABlend, "backward", "backward: blend (compiled)")
    if module.densifier is not None:
        timer.patch(module.densifier, "pre_backward", "densification")
        timer.patch(module.densifier, "post_backward", "densification")
    timer.patch(torch.optim.Adam, "step", "optimizer steps")  # one shared Adam
    timer.patch(module, "log", "logging (self.log, per step)")
    timer.patch(module, "log_dict", "logging (self.log, per step)")
    timer.patch(module.base, "activate", "base: activate")
    timer.patch(module, "training_step", "other (step glue, Lightning)")

    class SkipWarmup(L.Callback):
        """Phases count from step WARMUP on: the first steps load / compile the kernels."""

        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            if trainer.global_step == WARMUP:
                timer.total.clear()

    trainer = prun.build_trainer(cfg, Path(out), None)
    trainer.callbacks.append(SkipWarmup())
    dm = SceneDataModule(scene, val_frames=cfg.data.val_frames,
                         neighbour_offsets=module.criterion.neighbour_offsets(module.heads))
    t0, c0 = time.perf_counter(), time.process_time()
    if profile:  # torch.profiler's operator table (self CPU time), printed to stderr
        from torch.profiler import ProfilerActivity, profile as torch_profile

        with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
            trainer.fit(module, datamodule=dm)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=25),
              file=sys.stderr)
    else:
        trainer.fit(module, datamodule=dm)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = len(module.step_seconds)
    return {"steps": n, "threads": threads, "kernel": kernel, "wall_s": wall, "cpu_s": cpu,
            "step_median_ms": 1e3 * _median(module.step_seconds[n // 2:]),
            "gaussians": int(module.store.num_gaussians), "base": cfg.base.name,
            "phases_ms_per_step": {k: 1e3 * v / max(n - WARMUP, 1)
                                   for k, v in timer.total.items()}}


# ------------------------------------------------------------------------------ printing

def _print_case(r: dict) -> None:
    print(f"  {r['kernel']:5s} {r['threads']}T  wall median {r['median_ms']:8.1f} ms "
          f"(min {r['min_ms']:8.1f}; explicit fragment list {r['fragments_ms']:6.1f})  CPU median "
          f"{r['cpu_median_ms']:8.1f} ms  fragments {r['fragments']}  "
          f"peak RSS {r['peak_rss_mb']:.0f} MB")


def _print_train(r: dict) -> None:
    print(f"  {r['kernel']:5s} {r['threads']}T  base={r['base']}  {r['steps']} steps "
          f"({r['gaussians']} Gaussians at the end), step median {r['step_median_ms']:.1f} ms, "
          f"fit wall {r['wall_s']:.1f} s, CPU {r['cpu_s']:.1f} s; CPU per step, by phase:")
    phases = sorted(r["phases_ms_per_step"].items(), key=lambda kv: -kv[1])
    total = sum(v for _, v in phases)
    for name, ms in phases:
        print(f"      {name:40s} {ms:8.1f} ms  {100 * ms / max(total, 1e-9):5.1f} %")


def _sub(args: list[str]) -> dict:
    res = subprocess.run([sys.executable, __file__, *args, "--json"], capture_output=True,
                         text=True)
    if res.returncode:
        raise RuntimeError(f"bench subprocess {args} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", type=int, nargs=4, metavar=("N", "W", "H", "C"))
    ap.add_argument("--forward-only", action="store_true")
    ap.add_argument("--train-step", action="store_true")
    ap.add_argument("--profile", action="store_true",
                    help="with --train-step: print torch.profiler's operator table to stderr")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--kernel", default="numba", choices=["numba", "torch"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=40, help="training steps (--train-step)")
    ap.add_argument("--quick", action="store_true", help="2 repeats, 20 training steps")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    ap.add_argument("--goals", action="store_true",
                    help="only the issue-15 goal figures, then one whole default run "
                         "(~6-7 min on an idle 2-core CPU)")
    args = ap.parse_args()
    if args.goals:
        goals()
        return
    if args.case or args.train_step:
        if args.train_step:
            r = run_train_step(args.steps, args.threads, args.kernel, args.profile)
        else:
            r = run_case(*args.case, repeats=args.repeats, threads=args.threads,
                         kernel=args.kernel, forward_only=args.forward_only)
        print(json.dumps(r) if args.json else r)
        return
    repeats = 2 if args.quick else args.repeats
    steps = 20 if args.quick else args.steps
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads available; "
          f"medians of {repeats} after a warm-up; CPU = process CPU time (all threads), the "
          "figure to trust on a shared machine")
    for case, goal in (((20000, 160, 120, 51), "goal: <= 40 ms at 2 threads"),
                       ((20000, 160, 120, 3), ""), ((100000, 320, 240, 51), "")):
        print(f"# fwd+bwd, {case[0]} Gaussians, {case[1]}x{case[2]}, {case[3]} channels  {goal}")
        for threads in (1, 2):
            for kernel in ("numba", "torch"):
                reps = repeats if case[0] < 100000 else max(2, repeats // 2)
                _print_case(_sub(["--case", *map(str, case), "--threads", str(threads),
                                  "--kernel", kernel, "--repeats", str(reps)]))
    print("# forward only (no grad), 40000 Gaussians, 640x480, 3 channels  "
          "goal: <= 100 ms at 2 threads")
    for threads in (1, 2):
        for kernel in ("numba", "torch"):
            _print_case(_sub(["--case", "40000", "640", "480", "3", "--forward-only",
                              "--threads", str(threads), "--kernel", kernel,
                              "--repeats", str(repeats)]))
    print(f"# default training step (python train.py's configuration), {steps} steps")
    for threads in (1, 2):
        for kernel in ("numba", "torch"):
            _print_train(_sub(["--train-step", "--threads", str(threads), "--kernel", kernel,
                               "--steps", str(steps)]))


def goals() -> None:
    """The figures the goals of issue 15 are judged by, in one run (docs/performance.md):
    ~6-7 minutes on an idle 2-core CPU, most of it the whole default training run."""
    import os

    print(f"torch {torch.__version__}; load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} CPUs; OpenMP workers: OMP_WAIT_POLICY="
          f"{os.environ.get('OMP_WAIT_POLICY')} GOMP_SPINCOUNT={os.environ.get('GOMP_SPINCOUNT')}"
          " (psplat/__init__.py); wall medians (the goals are wall-clock on an idle machine)"
          " and process CPU time")
    r = _sub(["--case", "20000", "160", "120", "51", "--threads", "2", "--kernel", "numba",
              "--repeats", "15"])
    print("# goal: fwd+bwd 20k Gaussians, 160x120, 51 channels, 2 threads <= 40 ms")
    _print_case(r)
    r = _sub(["--case", "40000", "640", "480", "3", "--forward-only", "--threads", "2",
              "--kernel", "numba", "--repeats", "9"])
    print("# goal: forward only (no grad) 40k Gaussians, 640x480, 2 threads <= 100 ms")
    _print_case(r)
    print("# the default training step by phase, 2 threads (CPU per step, all threads)")
    _print_train(_sub(["--train-step", "--threads", "2", "--kernel", "numba", "--steps", "40"]))
    out = tempfile.mkdtemp(prefix="bench_goal_run_")
    cmd = [sys.executable, str(Path(__file__).resolve().parents[1] / "train.py"),
           "logger=none", f"hydra.run.dir={out}"]
    print("# goal: the default run, " + " ".join(cmd[1:]) + " (2 threads): training <= half "
          "of 473 s, i.e. <= 236 s (364 s at 46c9d30; PQ 89.2, mIoU 90.8, PSNR 32.26 there)")
    subprocess.run(cmd, check=True, capture_output=True)
    m = json.loads((Path(out) / "metrics.json").read_text())
    print(f"  training {m['train/wall_s']:.1f} s, median step {m['train/step_ms']:.1f} ms, "
          f"PQ {100 * m['test/pq']:.1f}, mIoU {100 * m['test/miou']:.1f}, "
          f"PSNR {m['test/psnr']:.2f}, {int(m['gaussians/count'])} Gaussians, {out}")


if __name__ == "__main__":
    main()
