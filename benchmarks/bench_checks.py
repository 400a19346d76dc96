"""Cost of the reliability checks: the divergence guard per training step, and the strict image
decode next to a plain cv2.imread.

    python benchmarks/bench_checks.py [--gaussians 40000 1000000] [--repeats 20]

Prints medians in milliseconds (pin with `taskset -c 0` on a shared machine and compare the
ratios of one run, not absolute figures across runs).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import torch
from omegaconf import OmegaConf

from psplat.data.checks import decode_image_strict
from psplat.train.divergence import DivergenceGuard

# Per-Gaussian widths of the default 3DGS + panoptic store (means, scales, quats, opacity, colour,
# semantic feature, instance feature).
WIDTHS = {"means": 3, "scales": 3, "quats": 4, "opacities": 1, "colors": 3, "semantic": 16, "instance": 32}
TERMS = ("rgb", "l1", "dssim", "sem", "ins_dice", "ins_bce", "loss", "psnr")


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


class _Module(torch.nn.Module):
    """Stands in for PanopticSplatting: a store of per-Gaussian parameters and a scene scale."""

    def __init__(self, n: int):
        super().__init__()
        self.params = torch.nn.ParameterDict({k: torch.nn.Parameter(torch.randn(n, w)) for k, w in WIDTHS.items()})
        self.store = SimpleNamespace(params=self.params)
        self.scene_scale = 2.0


def bench_guard(n: int, repeats: int) -> float:
    cfg = OmegaConf.create({"loss": {"weights": {"rgb": 1.0}}, "base": {"params": {"lr_means": 1.6e-4}}})
    guard, module = DivergenceGuard(cfg), _Module(n)
    trainer = SimpleNamespace(global_step=1, callback_metrics={f"train/{k}": torch.tensor(1.0) for k in TERMS})
    guard.on_train_start(trainer, module)
    return _median_ms(lambda: guard.on_train_batch_end(trainer, module, torch.tensor(1.0), None, 0), repeats)


def bench_decode(repeats: int) -> tuple[float, float]:
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur((rng.random((968, 1296, 3)) * 255).astype(np.uint8), (9, 9), 3)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "0.jpg"  # a ScanNet-size colour frame
        cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        plain = _median_ms(lambda: cv2.imread(str(path), cv2.IMREAD_COLOR), repeats)
        strict = _median_ms(lambda: decode_image_strict(path, cv2.IMREAD_COLOR, "colour image", "0"), repeats)
    return plain, strict


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gaussians", type=int, nargs="+", default=[40000, 1000000])
    p.add_argument("--repeats", type=int, default=20)
    args = p.parse_args()
    print(f"torch threads: {torch.get_num_threads()}")
    for n in args.gaussians:
        print(f"divergence guard, {n} Gaussians: {bench_guard(n, args.repeats):.2f} ms per step")
    plain, strict = bench_decode(args.repeats)
    print(f"1296x968 JPEG: cv2.imread {plain:.2f} ms, decode_image_strict {strict:.2f} ms "
          f"(ratio {strict / plain:.2f})")


if __name__ == "__main__":
    main()
