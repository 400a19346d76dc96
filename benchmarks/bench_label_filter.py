"""Label filter time per view: what `head.label_filter_px` adds to every predicted view.

    python benchmarks/bench_label_filter.py [--repeats 5] [--threads 1] [--device cpu|cuda]

Times `psplat.heads.label_filter.filter_probabilities` (the guided filter of the class or
object probabilities by the RGB render) on random maps at the viewer's default size, the
embedded scene's, and two camera sizes, with 10 channels (the classes) and 40 (object columns,
all present in the view: the worst case; absent columns are skipped).  Prints the median ms per
view.  Timings are not tests.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

SIZES = ((120, 160), (192, 256), (240, 320), (480, 640))
CHANNELS = (10, 40)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (0 = torch's default)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--radius", type=int, default=6)
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    from psplat.heads.label_filter import DEFAULT_EPS, filter_probabilities

    dev = torch.device(args.device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    g = torch.Generator().manual_seed(0)
    print(f"label filter, radius {args.radius}, {args.threads or torch.get_num_threads()} thread(s), {dev}")
    print(f"{'view':>10} {'channels':>8} {'median ms':>10}")
    for h, w in SIZES:
        rgb = torch.rand(h, w, 3, generator=g).to(dev)
        for c in CHANNELS:
            probs = torch.softmax(torch.randn(h, w, c, generator=g), -1).to(dev)
            filter_probabilities(probs, rgb, args.radius, DEFAULT_EPS)  # warm-up
            times = []
            for _ in range(args.repeats):
                sync()
                t0 = time.perf_counter()
                filter_probabilities(probs, rgb, args.radius, DEFAULT_EPS)
                sync()
                times.append(1000 * (time.perf_counter() - t0))
            print(f"{w:>4} x {h:<4} {c:>8} {statistics.median(times):>10.1f}")


if __name__ == "__main__":
    main()
