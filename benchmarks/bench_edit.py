"""Edit and pick figures of a trained run, on its held-out frames (prints; not a test).

    python benchmarks/bench_edit.py <run folder> [--objects 3]

For the objects with the most held-out pixels: the fraction of their pixels left after
`remove`, the worst frame's RGB PSNR outside a 3-px dilation of their former mask, the IoU of
the `keep` render (alpha > 0.5) with their former mask, and click-to-select hits on 10 random
pixels of their mask per frame: the figures in docs/viewer.md.
"""

import argparse
import copy

import cv2
import numpy as np
import torch

from psplat.eval import EvalConfig
from psplat.losses.photometric import psnr
from psplat.predict.objects import gaussian_labels
from psplat.predict.pipeline import render_frames
from psplat.tools.edit import edit_module
from psplat.tools.run_folder import load_run
from psplat.tools.view.pick import pick_object


def dilated(mask: torch.Tensor, px: int = 3) -> torch.Tensor:
    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    return torch.from_numpy(cv2.dilate(mask.numpy().astype(np.uint8), k) > 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run")
    ap.add_argument("--objects", type=int, default=3)
    args = ap.parse_args()
    run = load_run(args.run)
    scene, module, cls = run.scene, run.module, run.scene.classes
    render = lambda m: render_frames(m, scene, EvalConfig())  # noqa: E731
    f0 = render(module)
    ids, counts = torch.unique(torch.stack([f["panoptic_instance"] for f in f0]), return_counts=True)
    objs = [int(i) for i, _ in sorted(zip(ids.tolist(), counts.tolist()), key=lambda t: -t[1]) if i > 0]
    labels = gaussian_labels(module, cls.thing_ids)
    names = {o: cls.names[int(labels.query_class[o - 1])] for o in objs}
    print(f"{args.run}: {module.store.num_gaussians} Gaussians, {len(objs)} objects in held-out views")
    print("| object (held-out px) | remove: px left | remove: PSNR outside (worst) | keep: IoU | pick |")
    print("|---|---:|---:|---:|---:|")
    for t in objs[:args.objects]:
        m = copy.deepcopy(module)
        edit_module(m, cls.thing_ids, cls.names, remove=str(t))
        f1 = render(m)
        former = sum(int((f["panoptic_instance"] == t).sum()) for f in f0)
        left = sum(int((f["panoptic_instance"] == t).sum()) for f in f1)
        ps = [float(psnr(b["rgb"][~dilated(a["panoptic_instance"] == t)], a["rgb"][~dilated(a["panoptic_instance"] == t)]))
              for a, b in zip(f0, f1) if (a["panoptic_instance"] == t).any()]
        m = copy.deepcopy(module)
        edit_module(m, cls.thing_ids, cls.names, keep=str(t))
        f2 = render(m)
        inter = sum(int(((a["panoptic_instance"] == t) & (b["alpha"] > 0.5)).sum()) for a, b in zip(f0, f2))
        union = sum(int(((a["panoptic_instance"] == t) | (b["alpha"] > 0.5)).sum()) for a, b in zip(f0, f2))
        rng = np.random.default_rng(0)
        hits = tot = 0
        for k, f in enumerate(f0):
            i = scene.test_ids[k]
            cam = module.camera_of({"image": scene.images[i], "c2w": scene.c2w[i], "K": scene.K[i]})
            ys, xs = torch.nonzero(f["panoptic_instance"] == t, as_tuple=True)
            for j in rng.permutation(len(ys))[:10]:
                hits += pick_object(module, labels.instance, cam, int(xs[j]), int(ys[j])) == t
                tot += 1
        print(f"| {t} {names[t]} ({former}) | {left / former:.2%} | {min(ps):.1f} dB | {inter / union:.3f} "
              f"| {hits}/{tot} |")


if __name__ == "__main__":
    main()
