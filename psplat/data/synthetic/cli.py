"""`python -m psplat.data.synthetic --out DIR`: write one scene plus a preview and print a summary."""

from __future__ import annotations

import argparse
import time

from psplat.data.synthetic.config import SyntheticSceneConfig
from psplat.data.synthetic.generate import generate_scene, write_synthetic_scene
from psplat.data.synthetic.preview import summarize, write_preview


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Generate the synthetic panoptic RGB-D scene.")
    parser.add_argument("--out", required=True, help="scene folder to write (ScanNet layout)")
    parser.add_argument("--width", type=int, default=SyntheticSceneConfig.width)
    parser.add_argument("--height", type=int, default=SyntheticSceneConfig.height)
    parser.add_argument("--frames", type=int, default=SyntheticSceneConfig.num_frames)
    parser.add_argument("--seed", type=int, default=SyntheticSceneConfig.seed)
    parser.add_argument("--preview", default=None, help="montage PNG path (default <out>/preview.png)")
    args = parser.parse_args(argv)
    config = SyntheticSceneConfig(seed=args.seed, width=args.width, height=args.height,
                                  num_frames=args.frames)
    start = time.perf_counter()
    scene = generate_scene(config)
    rendered = time.perf_counter() - start
    root = write_synthetic_scene(scene, args.out)
    preview = write_preview(root, args.preview or root / "preview.png")
    print(summarize(scene))
    print(f"generated in {rendered:.1f} s, written in {time.perf_counter() - start - rendered:.1f} s "
          f"-> {root}\npreview: {preview}")
