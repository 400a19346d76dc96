"""How far the label filter's fast path (views above FULL_SIZE_MAX_PX) is from the full-size filter.

    python benchmarks/label_filter_fast_path.py outputs/<run> [--scale 4] [--views 3]

Renders the run's first held-out views at `scale` x their size (intrinsics scaled; 160 x 120 ->
640 x 480, over `psplat.heads.label_filter.FULL_SIZE_MAX_PX`), filters the class probabilities
once at full size and once by the fast guided filter (`auto_subsample`), and prints the share of
pixels whose predicted class agrees, next to the share the filter changes at all, with both
times. At the head's radius and at scale x that radius (the same reach in the scene). Figures,
not a test.
"""

from __future__ import annotations

import argparse
import time

import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="run folder or checkpoint")
    ap.add_argument("--scale", type=int, default=4)
    ap.add_argument("--views", type=int, default=3)
    args = ap.parse_args()

    import psplat.heads.label_filter as lf
    from psplat.data.views import device_view
    from psplat.tools.run_folder import load_run

    torch.set_grad_enabled(False)
    run = load_run(args.run)
    module, scene = run.module, run.scene
    module.train()  # the raw maps: Head.refine (the filter) runs in eval mode only
    head = module.heads["semantic"]
    if head.filter_radius_px is None:
        raise SystemExit(f"{args.run}: head.label_filter_px is null, nothing to compare")
    radius, s = int(head.filter_radius_px), args.scale
    fast_factor = lf.auto_subsample
    for i in list(scene.test_ids)[: args.views]:
        view = dict(device_view(scene, i, module.device))
        view["K"] = view["K"].clone()
        view["K"][:2] *= s
        h, w = view["image"].shape[:2]
        view["image"] = torch.zeros(h * s, w * s, 3)  # only its size is read by the render
        maps = module.render(view)
        probs, rgb = maps["semantic_logp"].exp(), maps["rgb"]
        raw = head.predicted_class(maps["semantic_logp"])
        line = [f"view {i} at {w * s}x{h * s} (fast path solves at 1/{fast_factor(h * s, w * s)}):"]
        for r in (radius, radius * s):
            got = {}
            for name, factor in (("full", lambda hh, ww: 1), ("fast", fast_factor)):
                lf.auto_subsample = factor
                try:
                    t0 = time.perf_counter()
                    q = lf.filter_probabilities(probs, rgb, r, head.filter_eps)
                    dt = time.perf_counter() - t0
                finally:
                    lf.auto_subsample = fast_factor
                got[name] = (head.predicted_class(torch.log(q.clamp_min(1e-8))), dt)
            same = float((got["full"][0] == got["fast"][0]).float().mean()) * 100
            changed = float((got["full"][0] != raw).float().mean()) * 100
            line.append(f"r={r}: fast = full on {same:.2f}% (the filter changes {changed:.2f}%), "
                        f"{got['full'][1]:.2f} s / {got['fast'][1]:.2f} s;")
        print(" ".join(line), flush=True)


if __name__ == "__main__":
    main()
