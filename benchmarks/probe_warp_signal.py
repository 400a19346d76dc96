"""What the label-warping term sees on a trained run: its size and gradients next to L_sem, and
whether the neighbour's render is a better label than the view's own where the two disagree.

    python benchmarks/probe_warp_signal.py RUN_DIR [--pairs 24]

For random (training view, neighbour at offset +-1/+-2) pairs it prints the means of: L_sem and
L_warp, the warp's valid-pixel share, the gradient norms of each term on the semantic features
and on the means when the neighbour is a full render with geometry gradients (the term's
design before `render_labels`), and over the warp-valid pixels with a ground-truth label: the
share where the pseudo label is wrong, the view's render is wrong, the two renders disagree, the
neighbour is right where the view is wrong, and wrong where the view is right. Ground truth is
read for this diagnosis only (`scene.load_ground_truth`), as the evaluation does.
"""

from __future__ import annotations

import argparse
import random

import torch

from psplat.data.views import scene_view
from psplat.losses import warp as W
from psplat.losses.criterion import WARP_ALPHA_MIN, warp_depth
from psplat.tools.run_folder import load_run


def _grad_norm(term, param) -> float:
    g = torch.autograd.grad(term, param, retain_graph=True, allow_unused=True)[0]
    return 0.0 if g is None else float(g.norm())


def probe_pair(module, scene, ids, k, o, gt) -> dict[str, float]:
    v, nb = scene_view(scene, ids[k]), scene_view(scene, ids[k + o])
    maps, nb_maps = module.render(v), module.render(nb, heads=("semantic",))
    pm, pn = maps["semantic_logp"].exp(), nb_maps["semantic_logp"].exp()
    dm = warp_depth(v["depth"], maps["depth"], "sensor_then_rendered")
    dn = warp_depth(nb["depth"], nb_maps["depth"], "sensor_then_rendered")
    warp, info = W.warp_loss(pm, dm, v["K"], v["c2w"], pn, nb["K"], nb["c2w"], depth_n=dn,
                             occlusion_tol=0.05, valid_m=maps["alpha"].detach() > WARP_ALPHA_MIN)
    sem = module.heads["semantic"].losses(maps, v)["sem"]
    p = module.params
    row = {"L_sem": float(sem.detach()), "L_warp": float(warp.detach()), "warp valid": info["valid_fraction"],
           "|grad| sem -> features": _grad_norm(sem, p["sem_feat"]),
           "|grad| warp -> features": _grad_norm(warp, p["sem_feat"]),
           "|grad| sem -> means": _grad_norm(sem, p["means"]),
           "|grad| warp -> means (full render)": _grad_norm(warp, p["means"])}
    with torch.no_grad():
        valid = info["valid"]
        u, vv, _ = W._warp_points(dm, v["K"], v["c2w"], nb["K"], nb["c2w"])
        u = torch.where(valid, u, torch.full_like(u, 0.5))
        vv = torch.where(valid, vv, torch.full_like(vv, 0.5))
        warped = W._sample(pn, W._to_grid(u, vv, pn.shape[1], pn.shape[0]).to(pn.dtype), "bilinear")
        own, other = pm.argmax(-1) + 1, warped.argmax(-1) + 1
        lab = valid & (gt > 0)
        n = lab.sum().clamp_min(1)
        pseudo = v["pseudo_semantic"].long()
        pl = lab & (pseudo > 0)
        row.update({
            "pseudo label wrong": float(((pseudo != gt) & pl).sum() / pl.sum().clamp_min(1)),
            "render wrong": float(((own != gt) & lab).sum() / n),
            "renders disagree": float(((own != other) & lab).sum() / n),
            "neighbour right where view wrong": float(((own != gt) & (other == gt) & lab).sum() / n),
            "neighbour wrong where view right": float(((own == gt) & (other != gt) & lab).sum() / n)})
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--pairs", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    run = load_run(args.run)
    module, scene = run.module, run.scene
    module.train()
    ids = list(scene.train_ids)
    gts, _ = scene.load_ground_truth(ids)
    rng = random.Random(args.seed)
    rows = []
    for _ in range(args.pairs):
        k, o = rng.randrange(len(ids)), rng.choice([-2, -1, 1, 2])
        if 0 <= k + o < len(ids):
            rows.append(probe_pair(module, scene, ids, k, o, gts[k]))
    print(f"{args.run}: mean over {len(rows)} pairs")
    for key in rows[0]:
        print(f"| {key} | {sum(r[key] for r in rows) / len(rows):.5f} |")


if __name__ == "__main__":
    main()
