"""Writers that export a ScanNet-layout scene (the tiny synthetic room) into each other layout,
with that layout's quirks, so the readers can be checked against a known source.

Quirks written on purpose:
  * Panoptic Lifting: JPEG colour only, pixel-centre-at-integer intrinsics, sequence-unique
    instance ids (a running counter over the sequence, > 255), segmentation_data.pkl things;
  * ScanNet++ iPhone: depth at half the colour resolution, an OPENCV camera in the COLMAP model,
    frame_XXXXXX names;
  * ScanNet++ DSLR: transforms with OpenGL axes *and* the toolkit's world permutation, COLMAP
    points in the un-permuted world, no depth;
  * COLMAP: written with pycolmap (cam_from_world), points3D from the depth;
  * nerfstudio: OpenGL camera axes in transform_matrix.
"""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import cv2
import numpy as np

from psplat.data import scene_writer
from psplat.data.readers.common import half_to_integer
from psplat.data.readers.scannetpp import WORLD_FROM_COLMAP
from psplat.data.scene_reader import (
    list_frames,
    read_color,
    read_depth,
    read_intrinsics,
    read_label,
    read_pose,
    read_splits,
)

GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])


class Source:
    """The ScanNet-layout source scene, read file by file (float64 poses, raw ids)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.frames = list_frames(root)
        self.train, self.test = read_splits(self.root, self.frames)
        self.K = read_intrinsics(root)  # psplat convention (+0.5 centres): the generator's
        self.c2w = {f: read_pose(root, f) for f in self.frames}

    def color(self, f):
        return read_color(self.root, f)

    def depth(self, f):
        return read_depth(self.root, f)

    def label(self, folder, f):
        return read_label(self.root / folder / f"{f}.png", f, folder)

    def size(self):
        rgb = self.color(self.frames[0])
        return rgb.shape[1], rgb.shape[0]

    def copy_masks(self, dst: Path, stem_of, gt: bool = True):
        dst.mkdir(parents=True, exist_ok=True)
        shutil.copy(self.root / "classes.json", dst / "classes.json")
        folders = ["pseudo_semantic", "pseudo_instance"] + (["gt_semantic", "gt_instance"] if gt else [])
        for folder in folders:
            for f in self.frames:
                scene_writer.write_label(dst / folder / f"{stem_of(f)}.png", self.label(folder, f))
        (dst / "splits.json").write_text(json.dumps({"train": [stem_of(f) for f in self.train],
                                                      "test": [stem_of(f) for f in self.test]}))

    def points(self, every: int = 4):
        """World points [P, 3] + colours of the back-projected depth of every `every`-th frame."""
        w, h = self.size()
        v, u = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
        pts, cols = [], []
        for f in self.frames[::every]:
            d = self.depth(f)
            ok = d > 0
            cam = np.stack([(u - self.K[0, 2]) / self.K[0, 0] * d, (v - self.K[1, 2]) / self.K[1, 1] * d, d], -1)[ok]
            pts.append(cam[::7] @ self.c2w[f][:3, :3].T + self.c2w[f][:3, 3])
            cols.append(self.color(f)[ok][::7])
        return np.concatenate(pts), np.concatenate(cols)


def write_panoptic_lifting(src: Source, dst: Path) -> dict:
    counter, ids = 1000, {}  # sequence-unique instance ids, well above 8 bit
    for f in src.frames:
        scene_writer.write_color(dst, f, src.color(f), ext=".jpg", jpeg_quality=100)
        scene_writer.write_depth(dst, f, src.depth(f))
        scene_writer.write_pose(dst, f, src.c2w[f])
        scene_writer.write_label(dst / "m2f_semantics" / f"{f}.png", src.label("pseudo_semantic", f))
        inst = src.label("pseudo_instance", f)
        out = np.zeros_like(inst)
        for j in np.unique(inst[inst > 0]):
            out[inst == j] = counter
            counter += 1
        ids[f] = out
        scene_writer.write_label(dst / "m2f_instance" / f"{f}.png", out)
        scene_writer.write_label(dst / "rs_semantics" / f"{f}.png", src.label("gt_semantic", f))
        scene_writer.write_label(dst / "rs_instance" / f"{f}.png", src.label("gt_instance", f))
    scene_writer.write_intrinsics(dst, half_to_integer(src.K))  # ScanNet's integer centres
    classes = json.loads((src.root / "classes.json").read_text())
    things = [c["id"] for c in classes if c["thing"]]
    with open(dst / "segmentation_data.pkl", "wb") as fh:
        pickle.dump({"num_semantic_classes": len(classes), "fg_classes": things,
                     "bg_classes": [c["id"] for c in classes if not c["thing"]]}, fh)
    scene_writer.write_splits(dst, src.train, src.test)
    return ids


def _colmap_model(src: Source, folder: Path, names: dict, model: str, world=np.eye(3), points=True):
    import pycolmap

    w, h = src.size()
    K = src.K
    params = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]] + ([0.0] * 4 if model == "OPENCV" else [])
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model=model, width=w, height=h, params=params, camera_id=1))
    for k, f in enumerate(src.frames):
        c2w = src.c2w[f]
        w2c = np.linalg.inv(c2w)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(w2c[:3, :3]), w2c[:3, 3])
        rec.add_image_with_trivial_frame(pycolmap.Image(name=names[f], camera_id=1, image_id=k + 1), pose)
    if points:
        pts, cols = src.points()
        for p, c in zip(pts, cols):
            rec.add_point3D(np.asarray(world.T @ p, np.float64), pycolmap.Track(), np.asarray(c, np.uint8))
    folder.mkdir(parents=True, exist_ok=True)
    rec.write(str(folder))


def write_colmap(src: Source, dst: Path, depth: bool = True):
    stem = lambda f: f"img_{int(f):04d}"
    for f in src.frames:
        scene_writer._imwrite(dst / "images" / f"{stem(f)}.png", cv2.cvtColor(src.color(f), cv2.COLOR_RGB2BGR))
        if depth:
            scene_writer._imwrite(dst / "depth" / f"{stem(f)}.png", np.round(src.depth(f) * 1000).astype(np.uint16))
    _colmap_model(src, dst / "sparse" / "0", {f: f"{stem(f)}.png" for f in src.frames}, "PINHOLE")
    src.copy_masks(dst, stem)
    return stem


def _transforms(src: Source, names: dict, world=np.eye(3)) -> dict:
    w, h = src.size()
    W = np.eye(4)
    W[:3, :3] = world
    frames = [{"file_path": names[f], "transform_matrix": (W @ src.c2w[f] @ GL_FROM_CV).tolist()}
              for f in src.frames]
    return {"camera_model": "OPENCV", "fl_x": src.K[0, 0], "fl_y": src.K[1, 1], "cx": src.K[0, 2],
            "cy": src.K[1, 2], "w": w, "h": h, "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0,
            "frames": frames}


def write_nerfstudio(src: Source, dst: Path):
    stem = lambda f: f"frame_{int(f):05d}"
    for f in src.frames:
        scene_writer._imwrite(dst / "images" / f"{stem(f)}.png", cv2.cvtColor(src.color(f), cv2.COLOR_RGB2BGR))
        scene_writer._imwrite(dst / "depth" / f"{stem(f)}.png", np.round(src.depth(f) * 1000).astype(np.uint16))
    (dst / "transforms.json").write_text(json.dumps(_transforms(src, {f: f"images/{stem(f)}.png" for f in src.frames})))
    src.copy_masks(dst, stem)
    return stem


def write_scannetpp(src: Source, dst: Path, depth_step: int = 2):
    """Both sensors of one ScanNet++ scene folder (the same frames as iPhone and as DSLR);
    the iPhone depth keeps every depth_step-th pixel (2: half the colour resolution)."""
    stem = lambda f: f"frame_{int(f):06d}"
    ip, dslr = dst / "iphone", dst / "dslr"
    for f in src.frames:
        rgb = cv2.cvtColor(src.color(f), cv2.COLOR_RGB2BGR)
        scene_writer._imwrite(ip / "rgb" / f"{stem(f)}.jpg", rgb, [cv2.IMWRITE_JPEG_QUALITY, 100])
        d = src.depth(f)
        low = d[::depth_step, ::depth_step]  # LiDAR depth below the colour resolution (256x192 vs 1920x1440)
        scene_writer._imwrite(ip / "depth" / f"{stem(f)}.png", np.round(low * 1000).astype(np.uint16))
        scene_writer._imwrite(dslr / "resized_undistorted_images" / f"{stem(f)}.JPG", rgb,
                              [cv2.IMWRITE_JPEG_QUALITY, 100])
    _colmap_model(src, ip / "colmap", {f: f"{stem(f)}.jpg" for f in src.frames}, "OPENCV")
    _colmap_model(src, dslr / "colmap", {f: f"{stem(f)}.JPG" for f in src.frames}, "PINHOLE")
    t = _transforms(src, {f: f"{stem(f)}.JPG" for f in src.frames}, WORLD_FROM_COLMAP)
    test = {f"{stem(f)}.JPG" for f in src.test}
    t["test_frames"] = [fr for fr in t["frames"] if fr["file_path"] in test]
    t["frames"] = [fr for fr in t["frames"] if fr["file_path"] not in test]
    (dslr / "nerfstudio").mkdir(parents=True, exist_ok=True)
    (dslr / "nerfstudio" / "transforms_undistorted.json").write_text(json.dumps(t))
    src.copy_masks(ip, stem)
    src.copy_masks(dslr, stem)
    (dslr / "splits.json").unlink()  # the DSLR split comes from frames / test_frames
    return stem
