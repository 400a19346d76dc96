"""A synthetic scene with 3x the objects: three generated rooms (seeds 0, 1, 2) side by side.

The generator has no object-count option, so this writes a ScanNet-layout scene whose frames are
the three rooms' frames, each room moved 20 m along x (no camera sees another room), instance
ids of room k offset by 100 k.  It has 3 x 14 = 42 thing instances.

    python benchmarks/three_rooms.py [dst]      (default .cache/psplat/three_rooms)
then e.g. python train.py data=scannet data.root=.cache/psplat/three_rooms data.pixel_centre=half
data.image_size=null data.init.stride=1 data.init.max_points=75000 trainer=fast
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

from psplat.data import scene_writer
from psplat.data.scene_reader import list_frames, read_label, read_pose, read_splits
from psplat.data.synthetic import ensure_synthetic_scene

OFFSET_M = 20.0


def write_three_rooms(dst: Path, cache: str = ".cache/psplat/scenes", seeds=(0, 1, 2)) -> Path:
    dst = Path(dst)
    if (dst / "splits.json").is_file():
        return dst
    train, test, n = [], [], 0
    for k, seed in enumerate(seeds):
        src = Path(ensure_synthetic_scene(cache, seed=seed))
        frames = list_frames(src)
        tr, te = read_splits(src, frames)
        for f in frames:
            name = str(n)
            n += 1
            (train if f in tr else test).append(name)
            for folder in ("color", "depth"):
                ext = next(p.suffix for p in (src / folder).glob(f"{f}.*"))
                (dst / folder).mkdir(parents=True, exist_ok=True)
                shutil.copy(src / folder / f"{f}{ext}", dst / folder / f"{name}{ext}")
            c2w = read_pose(src, f)
            c2w[0, 3] += OFFSET_M * k
            scene_writer.write_pose(dst, name, c2w)
            for folder in ("pseudo_semantic", "pseudo_instance", "gt_semantic", "gt_instance"):
                ids = read_label(src / folder / f"{f}.png", f, folder)
                if folder == "gt_instance":
                    ids = np.where(ids > 0, ids + 100 * k, 0)
                scene_writer.write_label(dst / folder / f"{name}.png", ids)
        if k == 0:
            shutil.copytree(src / "intrinsic", dst / "intrinsic", dirs_exist_ok=True)
            shutil.copy(src / "classes.json", dst / "classes.json")
    (dst / "splits.json").write_text(json.dumps({"train": train, "test": test}))
    return dst


if __name__ == "__main__":
    print(write_three_rooms(Path(sys.argv[1] if len(sys.argv) > 1 else ".cache/psplat/three_rooms")))
