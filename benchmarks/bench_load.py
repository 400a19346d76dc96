"""Time and peak memory to load a 3000-frame 320x240 scene (goal: <= 60 s, <= 2 GB).

    python benchmarks/bench_load.py [--frames 3000] [--size 320 240] [--stride 1]

Writes (once, cached under .cache/psplat/bench_load_<frames>_<w>x<h>/) a ScanNet-layout scene:
the embedded synthetic room's 80 frames, upsampled to the size and cycled to the frame count
(JPEG colour, uint16 depth and labels, ground truth), a fast writer of its own (generating
3000 frames would take the generator an hour).  Then loads it with the data=scannet reader in a
fresh process and prints the wall time, the process's peak RSS (VmHWM) and the scene's bytes.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

LOAD = r"""
import json, sys, time
from pathlib import Path
from omegaconf import OmegaConf
t_import = time.perf_counter()
from psplat.data.readers import read_scene
def rss(key):
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith(key):
            return float(line.split()[1]) / 1024
before = rss('VmRSS:')
Path('/proc/self/clear_refs').write_text('5')
t0 = time.perf_counter()
cfg = OmegaConf.create({'reader': {'_target_': 'psplat.data.readers.scannet.read'}, 'root': sys.argv[1], 'image_size': [int(sys.argv[2]), int(sys.argv[3])],
                        'pixel_centre': 'integer', 'lower_res_maps': True, 'frame_stride': int(sys.argv[4])})
scene = read_scene(cfg)
root = scene.root
wall = time.perf_counter() - t0
nbytes = sum(getattr(scene, k).nbytes for k in ('images', 'depths', 'pseudo_semantic', 'pseudo_instance'))
print(json.dumps({'frames': scene.num_frames, 'load_s': wall, 'peak_rss_mb': rss('VmHWM:'),
                  'rss_before_mb': before, 'scene_mb': nbytes / 2**20}))
"""


def write_scene(dst: Path, frames: int, size: tuple[int, int]) -> Path:
    import cv2
    import numpy as np

    from psplat.data import scene_writer
    from psplat.data.readers.common import half_to_integer
    from psplat.data.scene_reader import list_frames, read_intrinsics, read_label, read_pose
    from psplat.data.synthetic import ensure_synthetic_scene

    if (dst / "splits.json").is_file():
        return dst
    src = Path(ensure_synthetic_scene(str(REPO / ".cache" / "psplat" / "scenes")))
    names = list_frames(src)
    first = cv2.imread(str(next((src / "color").glob(f"{names[0]}.*"))))
    sx, sy = size[0] / first.shape[1], size[1] / first.shape[0]
    K = read_intrinsics(src)
    K[0] *= sx
    K[1] *= sy
    cache = {}
    for n in names:  # upsample each source frame once
        color = cv2.resize(cv2.imread(str(next((src / "color").glob(f"{n}.*")))), size, interpolation=cv2.INTER_LINEAR)
        maps = {f: cv2.resize(read_label(src / f / f"{n}.png", n, f).astype(np.uint16), size,
                              interpolation=cv2.INTER_NEAREST)
                for f in ("pseudo_semantic", "pseudo_instance", "gt_semantic", "gt_instance")}
        depth = cv2.resize(cv2.imread(str(src / "depth" / f"{n}.png"), cv2.IMREAD_UNCHANGED), size,
                           interpolation=cv2.INTER_NEAREST)
        cache[n] = (cv2.imencode(".jpg", color, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes(),
                    cv2.imencode(".png", depth)[1].tobytes(),
                    {f: cv2.imencode(".png", m)[1].tobytes() for f, m in maps.items()}, read_pose(src, n))
    for folder in ("color", "depth", "pose", "pseudo_semantic", "pseudo_instance", "gt_semantic", "gt_instance"):
        (dst / folder).mkdir(parents=True, exist_ok=True)
    for i in range(frames):
        jpg, depth, maps, pose = cache[names[i % len(names)]]
        (dst / "color" / f"{i}.jpg").write_bytes(jpg)
        (dst / "depth" / f"{i}.png").write_bytes(depth)
        for f, data in maps.items():
            (dst / f / f"{i}.png").write_bytes(data)
        scene_writer.write_pose(dst, str(i), pose)
    scene_writer.write_intrinsics(dst, half_to_integer(K))  # ScanNet's integer pixel centres
    shutil.copy(src / "classes.json", dst / "classes.json")
    test = [str(i) for i in range(frames) if i % 5 == 2]
    (dst / "splits.json").write_text(json.dumps({"train": [str(i) for i in range(frames) if i % 5 != 2],
                                                  "test": test}))
    return dst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--size", type=int, nargs=2, default=[320, 240])
    ap.add_argument("--stride", type=int, default=1)
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    dst = REPO / ".cache" / "psplat" / f"bench_load_{args.frames}_{args.size[0]}x{args.size[1]}"
    t0 = time.perf_counter()
    write_scene(dst, args.frames, tuple(args.size))
    print(f"scene {dst} ready in {time.perf_counter() - t0:.1f} s")
    out = subprocess.run([sys.executable, "-c", LOAD, str(dst), str(args.size[0]), str(args.size[1]),
                          str(args.stride)], cwd=REPO, capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"loaded {r['frames']} frames at {args.size[0]}x{args.size[1]} in {r['load_s']:.1f} s; "
          f"peak RSS {r['peak_rss_mb'] / 1024:.2f} GB (process before loading: {r['rss_before_mb'] / 1024:.2f} GB); "
          f"scene arrays {r['scene_mb'] / 1024:.2f} GB  [goal: <= 60 s, <= 2 GB]")


if __name__ == "__main__":
    main()
