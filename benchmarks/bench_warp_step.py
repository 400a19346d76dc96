"""Training-step time of the label-warping term: off, the full neighbour render, the labels-only
render (geometry fixed), at half resolution, and every k-th step.

One process, the default room and config (Hydra overrides may follow), the module's render +
criterion + backward of one view per step (no optimiser step, no densification: the same
Gaussians for every variant), the variants interleaved in blocks so that machine load hits them
alike. Run it with one thread through /work/heavy:

    /work/heavy python benchmarks/bench_warp_step.py [--steps 60] [--block 10] [override ...]

Prints a Markdown table: variant, ms per step (mean with the slowest and fastest 10% left out:
an every-k variant mixes two step kinds, so a median would pick one of them), x the warp-off step.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from psplat.losses.criterion import Criterion, WarpConfig
from psplat.train.datamodule import SceneViews
from psplat.train.job import build_module, load_scene_from_config

CONF = Path(__file__).resolve().parents[1] / "psplat" / "conf"


def variants(module) -> dict[str, tuple[dict, callable]]:
    """name -> (WarpConfig fields or None for off, the neighbour-render callable)."""
    def full(view, key, scale):  # every channel group, geometry gradients: the neighbour as a full view
        return module.render(view, heads=(key,))

    labels = module.render_labels
    return {
        "warp off": (None, labels),
        "full neighbour render (geometry gradients)": ({}, full),
        "labels only, geometry fixed": ({}, labels),
        "labels only, scale 0.5": ({"scale": 0.5}, labels),
        "labels only, every 2": ({"every": 2}, labels),
        "labels only, every 4, scale 0.5": ({"every": 4, "scale": 0.5}, labels),
    }


def _trimmed_mean(ts: list[float], cut: float = 0.1) -> float:
    ts = sorted(ts)
    k = int(len(ts) * cut)
    return statistics.fmean(ts[k:len(ts) - k])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60, help="timed steps per variant")
    ap.add_argument("--block", type=int, default=10, help="steps per variant before switching")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["logger=none", *args.overrides])
    scene = load_scene_from_config(cfg)
    module = build_module(cfg, scene)
    module.train()
    weights = {k: float(v) for k, v in cfg.loss.weights.items()}
    base_warp = dict(cfg.loss.warp)
    views = SceneViews(scene, scene.train_ids, list(base_warp["offsets"]))
    table = variants(module)
    times: dict[str, list[float]] = {name: [] for name in table}
    gen = torch.Generator().manual_seed(0)
    step = 0
    for _ in range(-(-args.steps // args.block) + 1):  # one extra block: warm-up, not timed
        for name, (extra, render) in table.items():
            w = dict(weights, warp=0.0 if extra is None else 1.0)
            module.criterion = Criterion(w, cfg.loss.ssim_lambda,
                                         WarpConfig.from_mapping({**base_warp, **(extra or {})}))
            for _ in range(args.block):
                view = views[int(torch.randint(len(views), (1,), generator=gen))]
                t0 = time.perf_counter()
                maps = module.render(view)
                total, _ = module.criterion(maps, view, module.heads, module.base, render=render, step=step)
                total.backward()
                dt = time.perf_counter() - t0
                module.zero_grad(set_to_none=True)
                if step >= len(table) * args.block:
                    times[name].append(dt)
                step += 1
    off = _trimmed_mean(times["warp off"])
    print(f"{len(scene.train_ids)} training views {scene.width}x{scene.height}, "
          f"{module.store.num_gaussians} Gaussians, {args.threads} thread(s), {args.steps} steps per variant")
    print("| variant | ms / step | x warp off |\n|:--|--:|--:|")
    for name, ts in times.items():
        med = _trimmed_mean(ts)
        print(f"| {name} | {1000 * med:.1f} | {med / off:.2f} |")


if __name__ == "__main__":
    main()
