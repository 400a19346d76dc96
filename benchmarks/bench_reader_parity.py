"""Is each reader lossless?  Export the embedded synthetic scene into every layout, train each
with the same seed and settings, and print PQ next to the native (ScanNet-layout) run.

    python benchmarks/bench_reader_parity.py [--steps 500] [--runs native,colmap,...] [--extra k=v ...]

Runs `python train.py` once per layout (experiment=fast, trainer=fast, logger=none, one thread) and
prints a table of PQ / mIoU / PSNR; also the depth-free COLMAP run (data.use_depth=false: the
Gaussians start from the model's points, no depth loss, warp on rendered depth) and the
head.num_queries comparison (auto vs a hand-set count) on the synthetic room and on the
3x-objects scene of benchmarks/three_rooms.py.  The layout writers are the tests' own
(tests/data/readers/writers.py).  Results go to outputs/reader_parity/<run>/metrics.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

sys.path.insert(0, str(REPO / "benchmarks"))
from three_rooms import write_three_rooms  # noqa: E402

from psplat.data.synthetic import ensure_synthetic_scene  # noqa: E402
from tests.data.readers import writers  # noqa: E402

CACHE = REPO / ".cache" / "psplat"


def layouts(src: writers.Source) -> dict[str, list[str]]:
    base = CACHE / "layouts"
    out = {}
    for kind, write in (("panoptic_lifting", writers.write_panoptic_lifting), ("colmap", writers.write_colmap),
                        ("nerfstudio", writers.write_nerfstudio), ("scannetpp", writers.write_scannetpp)):
        dst = base / kind
        if not (dst / ".done").is_file():
            write(src, dst)
            (dst / ".done").write_text("")
        out[kind] = dst
    full = base / "scannetpp_fulldepth"  # control: the iPhone layout with depth at colour resolution
    if not (full / ".done").is_file():
        writers.write_scannetpp(src, full, depth_step=1)
        (full / ".done").write_text("")
    # The real-data layouts default to SH degree 3 (real captures are view-dependent); the native
    # synthetic run has degree 0, so pin it to compare the readers and nothing else.
    common = ["data.image_size=null", "data.init.stride=1", "data.init.max_points=25000", "data.sh_degree=0"]
    return {
        "native": [],
        "panoptic_lifting": ["data=panoptic_lifting", f"data.root={out['panoptic_lifting']}", *common],
        "colmap": ["data=colmap", f"data.root={out['colmap']}", *common],
        "nerfstudio": ["data=nerfstudio", f"data.root={out['nerfstudio']}", *common],
        "scannetpp_iphone": ["data=scannetpp", "data.sensor=iphone", f"data.root={out['scannetpp']}", *common],
        "scannetpp_iphone_fulldepth": ["data=scannetpp", "data.sensor=iphone", f"data.root={full}", *common],
        "colmap_no_depth": ["data=colmap", f"data.root={out['colmap']}", "data.use_depth=false", *common],
        "native_q24": ["head.num_queries=24"],
        "three_rooms": ["data=scannet", f"data.root={write_three_rooms(CACHE / 'three_rooms')}",
                        "data.pixel_centre=half", "data.lower_res_maps=false", *common[:2], "data.sh_degree=0",
                        "data.init.max_points=75000"],
        "three_rooms_q50": ["data=scannet", f"data.root={CACHE / 'three_rooms'}", "data.pixel_centre=half",
                            "data.lower_res_maps=false", *common[:2], "data.sh_degree=0", "data.init.max_points=75000",
                            "head.num_queries=50"],
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--runs", default="native,panoptic_lifting,colmap,nerfstudio,scannetpp_iphone,colmap_no_depth")
    ap.add_argument("--extra", nargs="*", default=[])
    ap.add_argument("--jobs", type=int, default=1, help="runs in parallel (one thread each)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    src = writers.Source(Path(ensure_synthetic_scene(str(CACHE / "scenes"))))
    table = layouts(src)
    from concurrent.futures import ThreadPoolExecutor

    def run(name):
        out = REPO / "outputs" / "reader_parity" / (name if args.seed == 0 else f"{name}_seed{args.seed}")
        cmd = [sys.executable, "train.py", "experiment=fast", "trainer=fast", f"trainer.max_steps={args.steps}",
               "logger=none", "trainer.progress_bar=false", "trainer.num_threads=1", f"seed={args.seed}",
               f"output_dir={out}", *table[name], *args.extra]
        t0 = time.time()
        with open(out.parent / f"{out.name}.log", "w") as log:
            subprocess.run(cmd, cwd=REPO, check=True, stdout=log, stderr=subprocess.STDOUT)
        m = json.loads((out / "metrics.json").read_text())
        row = (name, 100 * m.get("test/pq", float("nan")), 100 * m.get("test/miou", float("nan")),
               m.get("test/psnr", float("nan")), time.time() - t0)
        print(f"{name:18s} PQ {row[1]:6.2f}  mIoU {row[2]:6.2f}  PSNR {row[3]:6.2f}  ({row[4]:.0f} s)", flush=True)
        return row

    (REPO / "outputs" / "reader_parity").mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        rows = list(pool.map(run, args.runs.split(",")))
    print("\n| run | PQ | mIoU | PSNR |\n|---|---:|---:|---:|")
    for name, pq, miou, ps, _ in rows:
        print(f"| {name} | {pq:.2f} | {miou:.2f} | {ps:.2f} |")


if __name__ == "__main__":
    main()
