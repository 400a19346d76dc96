"""`data=panoptic_lifting`: a scene preprocessed by Panoptic Lifting (nihalsid/panoptic-lifting).

Layout (data.root), as written by dataset/preprocessing/preprocess_scannet.py and read by
dataset/panopli.py:
    color/<n>.jpg  depth/<n>.png (uint16 mm, may be lower-res)  pose/<n>.txt (4x4 c2w)
    intrinsic/intrinsic_color.txt (4x4, ScanNet's)
    m2f_semantics/<n>.png   pseudo classes (uint16, the reduced 21-class ScanNet table)
    m2f_instance/<n>.png    pseudo instances: ids count up over the whole sequence
                            (instance_ctr in map_panoptic_coco), so they exceed 8 bit; read at
                            full width and renumbered per frame only if wider than uint16
    rs_semantics/<n>.png rs_instance/<n>.png   ground truth (evaluation only)
    segmentation_data.pkl   {num_semantic_classes, fg_classes (things), bg_classes, ...}
    splits.json             {"train": [...], "test": [...]} of frame names

Conventions checked in their code: poses are ScanNet's camera-to-world with OpenCV axes (panopli
builds rays (x - cx)/fx, (y - cy)/fy, 1 and rotates them by cam2world); their ray grid is
torch.linspace(0, W - 1, W), i.e. pixel centres at *integer* coordinates, so cx, cy get + 0.5 for
psplat; intrinsics scale with the image (their diag(W'/W, H'/H, 1) @ K), as psplat's.
Frames whose pose holds inf (ScanNet lost tracking; subsample_scannet skips them) are skipped.
`data.semantics_dir` / `data.instance_dir` pick other mask folders (e.g. their
filtered_semantics / filtered_instance).  m2f_probabilities/ is not used.
"""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import numpy as np

from psplat.data.classes import ClassInfo, ClassTable
from psplat.data.readers.common import (
    Frame,
    FrameList,
    assemble,
    check_frame_list,
    integer_to_half,
    load_gt_maps,
    read_depth_mm,
    read_id_map,
    read_image,
    target_size,
)
from psplat.data.scene_reader import SceneData, SceneFormatError, read_intrinsics, read_pose, read_splits

# resources/scannet_reduced_things.csv of Panoptic Lifting (class 0 = void); their thing flags
# come from segmentation_data.pkl's fg_classes, these names only label the table.
REDUCED_SCANNET = ("wall", "floor", "cabinet", "bed", "chair", "sofa", "table", "door", "window",
                   "counter", "shelves", "curtain", "ceiling", "refridgerator", "television", "person",
                   "toilet", "sink", "lamp", "bag", "otherprop")


def read_class_table(root: Path) -> ClassTable:
    path = root / "segmentation_data.pkl"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: Panoptic Lifting's segmentation_data.pkl not found (it holds "
                                "the thing classes: fg_classes)")
    with open(path, "rb") as f:
        data = pickle.load(f)  # the user's own dataset file (pickle is how Panoptic Lifting stores it)
    try:
        n = int(data["num_semantic_classes"])
        things = {int(c) for c in data["fg_classes"]}
    except (KeyError, TypeError, ValueError) as e:
        raise SceneFormatError(f"{path}: expected num_semantic_classes and fg_classes: {e}") from e
    names = ["void"] + (list(REDUCED_SCANNET) if n == len(REDUCED_SCANNET) + 1
                        else [f"class_{i}" for i in range(1, n)])
    return ClassTable(tuple(ClassInfo(i, names[i], i in things and i != 0) for i in range(n)))


def _frame_names(root: Path) -> list[str]:
    folder = root / "color"
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: colour folder not found (expected color/<n>.jpg)")
    names = [p.stem for p in folder.iterdir() if p.suffix.lower() == ".jpg"]
    if not names:
        raise FileNotFoundError(f"{folder}: no .jpg frames (Panoptic Lifting reads color/<n>.jpg)")
    return sorted(names, key=lambda y: int(y) if y.isdigit() else y)  # as panopli.py sorts


def read(cfg) -> SceneData:
    root = Path(cfg.root)
    sem_dir, inst_dir = cfg.get("semantics_dir", "m2f_semantics"), cfg.get("instance_dir", "m2f_instance")
    classes = read_class_table(root)
    names = _frame_names(root)
    train, test = read_splits(root, names)
    poses, kept = [], []
    for n in names:
        pose = read_pose(root, n)
        if np.isfinite(pose).all():
            poses.append(pose)
            kept.append(n)
    if len(kept) < len(names):
        warnings.warn(f"{root}: skipping {len(names) - len(kept)} frame(s) with non-finite poses", stacklevel=2)
    first = read_image(root / "color" / f"{kept[0]}.jpg", kept[0], "colour image")
    size = (int(first.shape[1]), int(first.shape[0]))
    K = integer_to_half(read_intrinsics(root, "color"))
    use_depth = cfg.get("use_depth") is not False
    fl = FrameList(root=root, names=kept, c2w=np.stack(poses), K=np.stack([K] * len(kept)),
                   color_sizes=[size] * len(kept), classes=classes,
                   train=[n for n in train if n in set(kept)], test=[n for n in test if n in set(kept)],
                   has_depth=use_depth,
                   notes=[f"Panoptic Lifting: intrinsic_color.txt has pixel centres at integers: cx, cy "
                          f"+ 0.5; pseudo masks from {sem_dir}/ and {inst_dir}/; thing classes "
                          f"{classes.thing_ids} from segmentation_data.pkl"])
    check_frame_list(fl, str(root))

    def read_frame(i: int) -> Frame:
        n = fl.names[i]
        return Frame(rgb=read_image(root / "color" / f"{n}.jpg", n, "colour image"),
                     depth=read_depth_mm(root / "depth" / f"{n}.png", n) if use_depth else None,
                     pseudo_semantic=read_id_map(root / sem_dir / f"{n}.png", n, f"{sem_dir} map"),
                     pseudo_instance=read_id_map(root / inst_dir / f"{n}.png", n, f"{inst_dir} map"))

    fl.color_paths = [root / "color" / f"{n}.jpg" for n in fl.names]
    scene = assemble(fl, read_frame, cfg.get("image_size"), cfg.get("frame_stride", 1), cfg.get("sharpest_of", 0))
    if (root / "rs_semantics").is_dir():
        default = target_size(fl, cfg.get("image_size"))

        def gt(frame_names: list[str], image_size=None):
            paths = [(root / "rs_semantics" / f"{n}.png", root / "rs_instance" / f"{n}.png") for n in frame_names]
            return load_gt_maps(paths, frame_names, tuple(image_size) if image_size else default, classes)

        scene.ground_truth_loader = gt
    return scene
