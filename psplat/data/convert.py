"""Write any readable scene in the ScanNet layout (one canonical form to inspect and hand-edit).

    psplat convert <src> <dst> --from colmap|nerfstudio|panoptic_lifting|scannetpp|scannet
        [--sensor iphone|dslr] [--image-size W H] [--no-depth]

The source is read with its data= reader (conf/data/<layout>.yaml defaults, at its own size
unless --image-size), then written with psplat.data.scene_writer: colour PNG (lossless), depth
uint16 mm (when the scene has depth), pose/<frame>.txt c2w (OpenCV axes), intrinsic_color.txt
with ScanNet's pixel centres at integers (cx, cy - 0.5: read it back with data=scannet, whose
data.pixel_centre=integer adds them again), masks, ground truth (when the layout has it),
classes.json and splits.json.  Frames are renamed 0..F-1 in capture order (ScanNet frame names
are integers); frame_names.json maps them back to the source's names.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf
from tqdm import tqdm

from psplat.conf import CONF_DIR
from psplat.data import scene_writer
from psplat.data.readers import read_scene
from psplat.data.readers.common import half_to_integer

CONF = CONF_DIR / "data"
# Every layout with a conf/data/<layout>.yaml (its reader named there), but the embedded room.
LAYOUTS = tuple(sorted(p.stem for p in CONF.glob("*.yaml") if p.stem != "synthetic"))


def data_config(layout: str, src: Path, sensor: str | None = None, image_size=None, use_depth=None):
    if layout not in LAYOUTS:
        raise ValueError(f"--from must be one of {LAYOUTS}, got '{layout}'")
    cfg = OmegaConf.load(CONF / f"{layout}.yaml")
    cfg.root = str(src)
    cfg.image_size = list(image_size) if image_size else None
    if sensor:
        cfg.sensor = sensor
    if use_depth is not None:
        cfg.use_depth = use_depth
    return cfg


def convert(src: Path, dst: Path, layout: str, sensor: str | None = None, image_size=None,
            use_depth=None) -> Path:
    cfg = data_config(layout, Path(src), sensor, image_size, use_depth)
    scene = read_scene(cfg)
    K = scene.K.double().numpy()
    if not np.allclose(K, K[:1], atol=1e-6):
        raise ValueError(f"{src}: frames have different intrinsics; the ScanNet layout holds one "
                         "intrinsic_color.txt (convert one camera at a time)")
    dst = Path(dst)
    if dst.exists() and any(dst.iterdir()):
        raise FileExistsError(f"{dst}: not empty (the converter never overwrites a scene)")
    names = {old: str(i) for i, old in enumerate(scene.frame_names)}
    test_names = [scene.frame_names[i] for i in scene.test_ids]
    try:
        gt_sem, gt_inst = scene.load_ground_truth(list(scene.test_ids), image_size=(scene.width, scene.height))
    except (FileNotFoundError, ValueError):  # the layout has no ground truth (ValueError: no loader)
        gt_sem = gt_inst = None
    gt_of = {n: k for k, n in enumerate(test_names)}
    frames = tqdm(scene.frame_names, desc=f"convert {Path(src).name}", unit="frame")
    for i, old in enumerate(frames):
        new = names[old]
        k = gt_of.get(old)
        scene_writer.write_frame(
            dst, new, color=scene.images.numpy()[i],
            depth=scene.depths[i].numpy() if scene.has_depth else None, c2w=scene.c2w[i].double().numpy(),
            pseudo_semantic=scene.pseudo_semantic[i].numpy(), pseudo_instance=scene.pseudo_instance[i].numpy(),
            gt_semantic=None if gt_sem is None or k is None else gt_sem[k].numpy(),
            gt_instance=None if gt_inst is None or k is None else gt_inst[k].numpy())
    scene_writer.write_intrinsics(dst, half_to_integer(K[0]))
    scene_writer.write_classes(dst, scene.classes)
    scene_writer.write_splits(dst, [names[scene.frame_names[i]] for i in scene.train_ids],
                              [names[n] for n in test_names])
    (dst / "frame_names.json").write_text(json.dumps({v: k for k, v in names.items()}, indent=1))
    logging.getLogger("psplat").info("wrote %d frames of %s (%s) to %s in the ScanNet layout%s",
                                     len(names), src, layout, dst, "" if scene.has_depth else " (no depth/)")
    return dst


def main(argv=None):
    ap = argparse.ArgumentParser(prog="psplat convert", description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("dst", type=Path)
    ap.add_argument("--from", dest="layout", required=True, choices=LAYOUTS)
    ap.add_argument("--sensor", choices=("iphone", "dslr"))
    ap.add_argument("--image-size", type=int, nargs=2, metavar=("W", "H"))
    ap.add_argument("--no-depth", action="store_true", help="leave depth out")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    out = convert(args.src, args.dst, args.layout, args.sensor, args.image_size, False if args.no_depth else None)
    print(out)


if __name__ == "__main__":
    main()
