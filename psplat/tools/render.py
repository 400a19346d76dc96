"""Render a video of a run: RGB | semantic | instance side by side, along a camera path.

    psplat render <run> [--path orbit|train|<file>] [--out video.mp4] [--width 320]
                        [--frames 120] [--fps 24]     (or python -m psplat.tools.render ...)

Paths: `orbit` circles the training cameras' centroid at their mean height, looking at the
point they look at (the least-squares meeting point of their optical axes); `train` plays the
training views in order; a file is a .json list of 4x4 camera-to-world matrices (OpenCV axes,
as pose/<frame>.txt) or a .npy [N, 4, 4].  Written as H.264 mp4 through imageio-ffmpeg (the
`viewer` extra) or, without it, OpenCV's mp4v writer.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from psplat.core.viz import caption_row, class_legend
from psplat.predict.objects import gaussian_labels, has_labels
from psplat.tools.run_folder import load_run
from psplat.tools.view.frames import camera_view, colorize, render_labels, scaled_K


def look_at(eye: Tensor, target: Tensor, up: Tensor) -> Tensor:
    """[3] eye, target, world up -> [4, 4] OpenCV camera-to-world (z forward, y down)."""
    z = target - eye
    z = z / z.norm().clamp_min(1e-9)
    x = torch.linalg.cross(-up, z)  # right = down x forward (right-handed x, y, z)
    if x.norm() < 1e-6:  # looking straight along up: any perpendicular will do
        x = torch.linalg.cross(torch.tensor([1.0, 0.0, 0.0]), z)
    x = x / x.norm()
    y = torch.linalg.cross(z, x)
    c2w = torch.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = x, y, z, eye
    return c2w


def axes_meeting_point(c2w: Tensor) -> Tensor:
    """[N, 4, 4] -> [3]: the point closest (least squares) to every camera's optical axis."""
    o, d = c2w[:, :3, 3].double(), c2w[:, :3, 2].double()
    d = d / d.norm(dim=-1, keepdim=True)
    proj = torch.eye(3, dtype=torch.float64) - d[:, :, None] * d[:, None, :]  # [N, 3, 3]
    A, b = proj.sum(0), (proj @ o[:, :, None]).sum(0)
    return torch.linalg.lstsq(A, b).solution.squeeze(-1).float()


def orbit_path(c2w: Tensor, n: int) -> Tensor:
    """n poses on a horizontal circle through the cameras' mean height, facing their target."""
    up = -c2w[:, :3, 1].mean(0)
    up = up / up.norm()
    centres = c2w[:, :3, 3]
    target = axes_meeting_point(c2w)
    mid = centres.mean(0)
    flat = (centres - mid) - ((centres - mid) @ up)[:, None] * up  # horizontal offsets
    radius = float(flat.norm(dim=-1).median().clamp_min(1e-3))
    a = flat[0] / flat[0].norm().clamp_min(1e-9) if flat[0].norm() > 1e-6 else torch.linalg.cross(up, torch.tensor([1.0, 0, 0]))
    b = torch.linalg.cross(up, a)
    t = torch.linspace(0, 2 * np.pi, n + 1)[:-1]
    eyes = mid + radius * (torch.cos(t)[:, None] * a + torch.sin(t)[:, None] * b)
    return torch.stack([look_at(e, target, up) for e in eyes])


def load_path(spec: str, scene, n: int) -> Tensor:
    """--path value -> [F, 4, 4] camera-to-world poses."""
    train = scene.c2w[scene.train_ids]
    if spec == "orbit":
        return orbit_path(train, n)
    if spec == "train":
        return train
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"--path {spec}: expected orbit, train or a .json/.npy file of 4x4 poses")
    poses = np.load(path) if path.suffix == ".npy" else np.asarray(json.loads(path.read_text()), np.float32)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"{path}: expected [N, 4, 4] camera-to-world matrices, got shape {poses.shape}")
    return torch.as_tensor(poses, dtype=torch.float32)


@torch.no_grad()
def video_frame(module, labels, scene, c2w: Tensor, K: Tensor, width: int, height: int,
                groups=None) -> np.ndarray:
    """One frame: captioned RGB | semantic | instance tiles (RGB only without panoptic heads);
    groups: the run's grouping of queries into objects (`Run.groups`)."""
    q_class = labels.query_class if labels is not None else None
    maps = render_labels(module, camera_view(c2w, K, width, height), "semantic" if labels is not None else "rgb",
                         q_class, scene.classes.thing_ids, groups)
    n_cls, n_obj = scene.classes.num_classes, int(q_class.shape[0]) if q_class is not None else 0
    tiles = [colorize(maps, "rgb", n_cls, n_obj)]
    names = ["RGB"]
    if labels is not None:
        tiles += [colorize(maps, "semantic", n_cls, n_obj), colorize(maps, "instance", n_cls, n_obj)]
        names += ["semantic", "instance"]
    return caption_row(tiles, names)


def write_video(path: Path, frames: list[np.ndarray], fps: int) -> None:
    """uint8 [H, W, 3] frames -> mp4 (H.264 via imageio-ffmpeg when installed, else OpenCV mp4v)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    try:
        import imageio_ffmpeg
    except ImportError:
        import cv2

        out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not out.isOpened():
            raise RuntimeError(f"OpenCV cannot write {path}; pip install 'psplat[viewer]' for imageio-ffmpeg")
        for f in frames:
            out.write(np.ascontiguousarray(f[..., ::-1]))
        out.release()
        return
    # H.264 wants even sizes
    frames = [np.pad(f, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") for f in frames]
    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, quality=7, macro_block_size=1)
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()


def render_video(run, path_spec: str = "orbit", out: Path | None = None, width: int | None = None,
                 num_frames: int = 120, fps: int = 24) -> Path:
    scene, module = run.scene, run.module
    width = int(width or scene.width)
    height = int(round(width * scene.height / scene.width))
    K = scaled_K(scene.K[scene.train_ids[0]], width / scene.width, height / scene.height)
    labels = gaussian_labels(module, scene.classes.thing_ids, run.groups) if has_labels(module) else None
    poses = load_path(path_spec, scene, num_frames)
    name = path_spec if path_spec in ("orbit", "train") else Path(path_spec).stem
    frames = [video_frame(module, labels, scene, c2w, K, width, height, run.groups)
              for c2w in tqdm(poses, desc=f"render {name}", unit="frame")]
    if labels is not None:  # the class legend under every frame
        legend = class_legend(scene.classes.names, frames[0].shape[1])
        frames = [np.concatenate([f, legend], 0) for f in frames]
    out = Path(out) if out else run.run_dir / "renders" / f"video_{name}.mp4"
    write_video(out, frames, fps)
    return out


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(prog="psplat render", description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="run folder or checkpoint")
    ap.add_argument("--path", default="orbit", help="orbit | train | <poses .json/.npy>")
    ap.add_argument("--out", type=Path, default=None, help="default: <run>/renders/video_<path>.mp4")
    ap.add_argument("--width", type=int, default=None, help="tile width (default: the scene's)")
    ap.add_argument("--frames", type=int, default=120, help="frames of the orbit")
    ap.add_argument("--fps", type=int, default=24)
    args = ap.parse_args(argv)
    out = render_video(load_run(args.run), args.path, args.out, args.width, args.frames, args.fps)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()
