"""Scale benchmark: the default job's costs on the house scene, and how they grow.

    python benchmarks/bench_scale.py [--frames 2000] [--size 640 480] [--strides 64 32 16]
        [--eval-strides 64 32] [--load-strides 8 4 2 1] [--steps-stride 8]
        [--gaussians 40000 150000 300000] [--steps 10] [--threads 1] [--skip frames|steps]
        [--cache-dir DIR] [--out results.json]

The scene: `data.synthetic.layout=house` (6 furnished rooms, 84 thing instances, the camera
walking through them), `--frames` frames at `--size`, supersample 1, generated once into
--cache-dir (psplat.data.synthetic; a progress bar shows while it builds).  Every measurement
runs in a fresh process (so each peak RSS is its own) with the default job's config otherwise,
the frame count set by `data.frame_stride` (2000 frames: stride 8 = 250 frames, 1 = 2000):

  frames sweep   each of --strides: load, each mask-repair check (psplat/mask_repair, in the
                 order `repair` runs them), query start (the heads' build, psplat/heads/query_init),
                 module build (initial Gaussians), and, for --eval-strides, the evaluation
                 (psplat/predict/pipeline.evaluate_run); time and peak RSS (VmHWM, reset per
                 phase) of each;
  load sweep     each of --load-strides: loading alone (larger scenes than the checks allow);
  steps sweep    --steps training steps at each of --gaussians (data.init.max_points) and both
                 --size and --small-size (data.image_size), on --steps-stride's frames, timed by
                 phase: data (the view decoded from the compact stacks), project, rasterize
                 (the forward draw), heads+loss (the rest of render and the criterion),
                 backward, optimizer; the median over the steps after two warm-up ones.

Then prints the tables and, per phase, the exponent b of a least-squares fit time ~ a x^b over
the frames (x = frames; the evaluation: x = scored frames) or the Gaussians: b = 1 is linear.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"

CHILD = r"""
import json, statistics, sys, time
from pathlib import Path
spec = json.loads(sys.argv[1])
import torch
torch.set_num_threads(spec['threads'])
from hydra import compose, initialize_config_dir
from psplat.data.readers import read_scene
from psplat.data.views import scene_view
from psplat.mask_repair import MaskRepairConfig, repair
from psplat.train import job

def rss(key):
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith(key):
            return float(line.split()[1]) / 1024

out = {'spec': spec, 'phases': {}}
def phase(name, fn):
    Path('/proc/self/clear_refs').write_text('5')  # peak RSS (VmHWM) from here
    t0 = time.perf_counter()
    value = fn()
    out['phases'][name] = {'s': time.perf_counter() - t0, 'peak_rss_mb': rss('VmHWM:'), 'rss_mb': rss('VmRSS:')}
    print(name, json.dumps(out['phases'][name]), file=sys.stderr, flush=True)
    return value

with initialize_config_dir(config_dir=spec['conf'], version_base='1.3'):
    cfg = compose(config_name='train', overrides=spec['overrides'])
torch.manual_seed(0)
out['rss_start_mb'] = rss('VmRSS:')
scene = phase('load', lambda: read_scene(cfg.data))
out['frames'] = scene.num_frames
out['size'] = [scene.width, scene.height]
out['scene_mb'] = sum(getattr(scene, k).nbytes for k in ('images', 'depths', 'pseudo_semantic', 'pseudo_instance')) / 2**20
if spec['checks']:
    full = MaskRepairConfig.from_mapping(cfg.get('mask_repair'))
    off = MaskRepairConfig.off()
    import dataclasses
    # repair() runs its checks in this order; one at a time here, on the same scene, is the same run.
    for key, name in (('depth_tol', 'check depth_tol'), ('segment_vote', 'check segment_vote'),
                      ('segment_split', 'check segment_split'), ('view_vote', 'check view_vote')):
        if getattr(full, key) is None:
            continue
        only = dataclasses.replace(full, **{k: None for k in ('depth_tol', 'segment_vote', 'segment_split', 'view_vote') if k != key})
        phase(name, lambda: repair(scene, only))
if not spec['module']:
    out['peak_rss_mb'] = max(p['peak_rss_mb'] for p in out['phases'].values())
    print('RESULT ' + json.dumps(out))
    sys.exit(0)
phase('query start', lambda: job.build_heads(cfg, scene))
module = phase('module build', lambda: job.build_module(cfg, scene))
out['gaussians'] = int(module.store.num_gaussians)

if spec['steps']:
    opt = module.configure_optimizers()[0][0]
    module.train()
    ras = module.rasterizer
    timers = {}
    def timed(key, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            r = fn(*a, **k)
            timers[key] = timers.get(key, 0.0) + time.perf_counter() - t0
            return r
        return wrapper
    ras.project, ras.render = timed('project', ras.project), timed('rasterize', ras.render)
    from psplat.train.datamodule import SceneViews
    views = SceneViews(scene, scene.train_ids, module.criterion.neighbour_offsets(module.heads))
    rows = []
    def steps():
        g = torch.Generator().manual_seed(0)
        for k in range(spec['steps']):
            timers.clear()
            t = {}
            t0 = time.perf_counter()
            view = views[int(torch.randint(len(views), (1,), generator=g))]
            t['data'] = time.perf_counter() - t0
            t1 = time.perf_counter()
            maps = module.render(view)
            total, _ = module.compute_losses(maps, view)
            t2 = time.perf_counter()
            total.backward()
            t3 = time.perf_counter()
            opt.step(); opt.zero_grad(set_to_none=True)
            for head in module.heads.values():
                head.after_step()
            t4 = time.perf_counter()
            t['project'] = timers.get('project', 0.0)
            t['rasterize'] = timers.get('rasterize', 0.0)
            t['heads+loss'] = (t2 - t1) - t['project'] - t['rasterize']
            t['backward'], t['optimizer'], t['step'] = t3 - t2, t4 - t3, t4 - t0
            rows.append(t)
    phase('steps', steps)
    keep = rows[2:] if len(rows) > 3 else rows
    out['step'] = {k: statistics.median(r[k] for r in keep) for k in keep[0]}
    out['step_gaussians'] = int(module.store.num_gaussians)

if spec['eval']:
    from psplat.predict.pipeline import evaluate_run
    metrics, _ = phase('evaluation', lambda: evaluate_run(module, scene, Path(spec['run_dir']), job.eval_config_of(cfg)))
    out['eval_frames'] = len(job.eval_config_of(cfg).frame_ids(scene))
    out['metrics'] = {k: v for k, v in metrics.items() if k in ('test/pq', 'test/psnr')}
out['peak_rss_mb'] = max(p['peak_rss_mb'] for p in out['phases'].values())
print('RESULT ' + json.dumps(out))
"""


def scene_overrides(args) -> list[str]:
    w, h = args.size
    return ["data=synthetic", "++data.synthetic.layout=house", "++data.synthetic.supersample=1",
            f"data.synthetic.width={w}", f"data.synthetic.height={h}",
            f"data.synthetic.num_frames={args.frames}", f"data.cache_dir={args.cache_dir}",
            "logger=none", "trainer.progress_bar=false", f"trainer.num_threads={args.threads}"]


def run_child(args, overrides: list[str], checks: bool, steps: int, eval_: bool, tag: str,
              module: bool = True) -> dict:
    spec = {"conf": str(CONF), "overrides": overrides, "checks": checks, "steps": steps, "eval": eval_,
            "module": module, "threads": args.threads, "run_dir": str(Path(args.work_dir) / tag)}
    print(f"\n[{tag}] {' '.join(o for o in overrides if 'stride' in o or 'max_points' in o or 'image_size' in o)}",
          flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(spec)], cwd=REPO, text=True,
                          stdout=subprocess.PIPE, stderr=sys.stderr)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode or not lines:
        raise SystemExit(f"[{tag}] child failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}")
    out = json.loads(lines[-1][len("RESULT "):])
    out["wall_s"] = time.perf_counter() - t0
    return out


def fit_exponent(x, y) -> float:
    """b of the least-squares line log y = log a + b log x (nan for fewer than two points)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def frames_table(rows: list[dict]) -> str:
    names = [n for n in rows[-1]["phases"]]
    head = "| phase | " + " | ".join(f"{r['frames']} frames: s / peak GB" for r in rows) + " | exponent (frames) |"
    out = [head, "|" + "---|" * (len(rows) + 2)]
    for n in names:
        cells, xs, ys = [], [], []
        for r in rows:
            p = r["phases"].get(n)
            if p is None:
                cells.append("-")
                continue
            cells.append(f"{p['s']:.1f} / {p['peak_rss_mb'] / 1024:.2f}")
            x = r.get("eval_frames", r["frames"]) if n == "evaluation" else r["frames"]
            xs.append(x)
            ys.append(p["s"])
        out.append(f"| {n} | " + " | ".join(cells) + f" | {fit_exponent(xs, ys):.2f} |")
    out.append("| whole process peak RSS (GB) | " + " | ".join(f"{r['peak_rss_mb'] / 1024:.2f}" for r in rows) + " | |")
    return "\n".join(out)


def steps_table(rows: list[dict]) -> str:
    keys = ["data", "project", "rasterize", "heads+loss", "backward", "optimizer", "step"]
    out = ["| size | Gaussians | " + " | ".join(f"{k} (s)" for k in keys) + " | peak GB |",
           "|" + "---|" * (len(keys) + 3)]
    for r in rows:
        out.append(f"| {r['size'][0]}x{r['size'][1]} | {r['step_gaussians']:,} | "
                   + " | ".join(f"{r['step'][k]:.3f}" for k in keys)
                   + f" | {r['phases']['steps']['peak_rss_mb'] / 1024:.2f} |")
    for size in sorted({tuple(r["size"]) for r in rows}, reverse=True):
        sub = [r for r in rows if tuple(r["size"]) == size]
        exps = [f"{k} {fit_exponent([r['step_gaussians'] for r in sub], [r['step'][k] for r in sub]):.2f}"
                for k in keys if k != "data"]
        out.append(f"\nexponent in Gaussians at {size[0]}x{size[1]}: " + ", ".join(exps))
    return "\n".join(out)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=2000)
    p.add_argument("--size", type=int, nargs=2, default=(640, 480))
    p.add_argument("--strides", type=int, nargs="+", default=[64, 32, 16],
                   help="frame strides of the sweep with checks, query start and initial Gaussians")
    p.add_argument("--eval-strides", type=int, nargs="*", default=[64, 32],
                   help="of those, the ones also evaluated")
    p.add_argument("--load-strides", type=int, nargs="*", default=[8, 4, 2, 1],
                   help="frame strides measured for loading only (larger scenes than the sweep)")
    p.add_argument("--steps-stride", type=int, default=8, help="frame stride of the steps sweep")
    p.add_argument("--gaussians", type=int, nargs="+", default=[40000, 150000, 300000])
    p.add_argument("--small-size", type=int, nargs=2, default=(320, 240))
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--skip", nargs="*", default=[], choices=["frames", "steps"])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--cache-dir", default=str(REPO / ".cache/psplat/scenes"))
    p.add_argument("--work-dir", default="/tmp/bench_scale")
    p.add_argument("--out", default=None, help="write every figure as JSON here")
    args = p.parse_args(argv)

    results = {"args": vars(args), "frames": [], "steps": []}

    def save():
        if args.out:
            Path(args.out).write_text(json.dumps(results, indent=1))

    base = scene_overrides(args)
    if "frames" not in args.skip:
        evals = args.eval_strides
        for stride in args.strides:
            n = len(range(0, args.frames, stride))
            results["frames"].append(run_child(args, base + [f"data.frame_stride={stride}"], checks=True, steps=0,
                                               eval_=stride in evals, tag=f"frames_{n}"))
            save()
        print("\n" + frames_table(results["frames"]))
        for stride in args.load_strides:
            n = len(range(0, args.frames, stride))
            results.setdefault("load", []).append(run_child(
                args, base + [f"data.frame_stride={stride}"], checks=False, steps=0, eval_=False,
                tag=f"load_{n}", module=False))
            save()
        if results.get("load"):
            print("\n" + frames_table(results["load"]))
    if "steps" not in args.skip:
        for size in (tuple(args.size), tuple(args.small_size)):
            for g in args.gaussians:
                extra = [f"data.frame_stride={args.steps_stride}", f"data.init.max_points={g}",
                         f"base.densify.max_gaussians={max(g, 300000)}"]
                if size != tuple(args.size):
                    extra.append(f"data.image_size=[{size[0]},{size[1]}]")
                results["steps"].append(run_child(args, base + extra, checks=False, steps=args.steps, eval_=False,
                                                  tag=f"steps_{size[0]}x{size[1]}_{g}"))
                save()
        print("\n" + steps_table(results["steps"]))
    save()


if __name__ == "__main__":
    main()
