"""Peak memory of the instance head, local vs global cross attention (the paper's Table IV).

For N scene Gaussians with about a quarter inside the view frustum, one forward + backward of
the instance branch (attention A(q, g), softmax over queries, alpha compositing of the query
maps, a loss) is run in a fresh subprocess per configuration, and the growth of the process's
peak RSS over its resident size just before the step is reported.

    python benchmarks/bench_attention_memory.py [--sizes 100000 300000 600000] [--queries 32]

Prints a Markdown table: N, visible, local MB, global MB, local/global.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def run_one(n: int, mode: str, queries: int, width: int, height: int) -> dict:
    import torch

    from psplat.core.cameras import Camera
    from psplat.heads.instance import InstanceHead
    from psplat.rasterizers import TorchRasterizer

    torch.manual_seed(0)
    torch.set_num_threads(2)
    n_in = n // 4
    # A quarter of the Gaussians on a wall 3 m in front of the camera, the rest behind it.
    front = torch.rand(n_in, 3) * torch.tensor([3.0, 2.2, 0.3]) + torch.tensor([-1.5, -1.1, 3.0])
    back = torch.rand(n - n_in, 3) * torch.tensor([6.0, 4.0, 3.0]) + torch.tensor([-3.0, -2.0, -4.0])
    means = torch.cat([front, back])
    quats = torch.zeros(n, 4)
    quats[:, 0] = 1
    scales = torch.full((n, 3), 0.01)
    opac = torch.full((n,), 0.8)
    fx = width / 1.15
    cam = Camera(torch.eye(4), torch.tensor([[fx, 0, width / 2], [0, fx, height / 2], [0, 0, 1]]), width, height)
    rast = TorchRasterizer()
    head = InstanceHead(num_queries=queries, feature_dim=32, attention=mode, thing_ids=(1,))
    feat = head.init_params(means)["ins_feat"].value.requires_grad_(True)
    with torch.no_grad():
        proj = rast.project(means, quats, scales, opac, cam)
    geom = type("G", (), {"means": means})()
    before = _rss_mb()
    ch = head.gaussian_channels({"ins_feat": feat}, geom, proj.ids)
    out = rast.render(proj, ch).channels
    loss = out.square().mean()
    loss.backward()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"n": n, "visible": int(proj.ids.numel()), "mode": mode, "delta_mb": peak - before}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 300_000, 600_000])
    ap.add_argument("--queries", type=int, default=32)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--one", nargs=2, metavar=("N", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(run_one(int(args.one[0]), args.one[1], args.queries, args.width, args.height)))
        return
    rows = []
    for n in args.sizes:
        res = {}
        for mode in ("local", "global"):
            # A fresh process per case, so peaks don't mask each other.
            out = subprocess.run([sys.executable, __file__, "--one", str(n), mode, "--queries",
                                  str(args.queries), "--width", str(args.width), "--height", str(args.height)],
                                 check=True, capture_output=True, text=True)
            res[mode] = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(res)
    print(f"instance head forward+backward, Q={args.queries}, {args.width}x{args.height}, "
          "peak RSS growth over the step (MB)")
    print("| N | visible | local MB | global MB | local / global |")
    print("|---:|---:|---:|---:|---:|")
    for r in rows:
        lo, gl = r["local"]["delta_mb"], r["global"]["delta_mb"]
        print(f"| {r['local']['n']} | {r['local']['visible']} | {lo:.0f} | {gl:.0f} | {lo / gl:.2f} |")


if __name__ == "__main__":
    main()
