"""Viewer render time per frame: what `python -m psplat.tools.view` spends on one picture.

    python benchmarks/bench_viewer.py [--run <run folder>] [--repeats 5] [--threads 0]

Renders a training view of the embedded scene through the viewer's own path
(psplat.tools.view.frames: render_labels + colorize) at 640x480 and at the Viewer Res slider's
default (256 px on the long side, 256x192), in rgb and panoptic modes, and prints the median ms
per frame and the frames per second.  Without --run it uses the default config's initial scene
(Gaussians back-projected from the training frames, untrained heads): the same Gaussian count
class as a trained run, so the same cost.  Timings are not tests.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

CONF = Path(__file__).resolve().parents[1] / "conf"


def initial_run():
    """The default config's module before training, on the embedded scene."""
    from hydra import compose, initialize_config_dir

    from psplat.tools.run_folder import Run
    from psplat.train.job import build_module, load_scene_from_config

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["logger=none"])
    scene = load_scene_from_config(cfg)
    return Run(cfg, scene, build_module(cfg, scene).eval(), Path("."), Path("."))


def main() -> None:
    from psplat.predict.objects import gaussian_labels, has_labels
    from psplat.tools.run_folder import load_run
    from psplat.tools.view.app import DEFAULT_RES
    from psplat.tools.view.frames import camera_view, colorize, render_labels, scaled_K

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", default=None, help="a trained run folder (default: the initial scene)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    run = load_run(args.run) if args.run else initial_run()
    scene, module = run.scene, run.module
    labels = gaussian_labels(module, scene.classes.thing_ids) if has_labels(module) else None
    q_class = labels.query_class if labels is not None else None
    n_obj = int(q_class.shape[0]) if q_class is not None else 0
    i = scene.train_ids[0]
    print(f"scene {scene.width}x{scene.height}, {module.store.num_gaussians} Gaussians, "
          f"rasterizer {type(module.rasterizer).__name__}, {torch.get_num_threads()} threads")
    # CPU ms: the process's CPU time; with --threads 1 on a shared machine it is the frame's cost
    # on an idle core, where wall ms also counts time spent waiting for the core.
    print("| size | mode | median wall ms / frame | median CPU ms / frame | fps (wall) |")
    print("|---|---|---:|---:|---:|")
    sizes = [(640, 480), (DEFAULT_RES, DEFAULT_RES * 3 // 4)]
    for w, h in sizes:
        K = scaled_K(scene.K[i], w / scene.width, h / scene.height)
        view = camera_view(scene.c2w[i], K, w, h)
        for mode in ("rgb", "panoptic") if labels is not None else ("rgb",):
            times, cpu = [], []
            for r in range(args.repeats + 1):  # the first is a warm-up
                t0, c0 = time.perf_counter(), time.process_time()
                maps = render_labels(module, view, mode, q_class, scene.classes.thing_ids)
                colorize(maps, mode, scene.classes.num_classes, n_obj)
                if r:
                    times.append(1000 * (time.perf_counter() - t0))
                    cpu.append(1000 * (time.process_time() - c0))
            ms, cpu_ms = statistics.median(times), statistics.median(cpu)
            print(f"| {w}x{h} | {mode} | {ms:.0f} | {cpu_ms:.0f} | {1000 / ms:.1f} |")


if __name__ == "__main__":
    main()
