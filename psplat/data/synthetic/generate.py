"""Rendering every frame of a config, writing it in the ScanNet layout, and the cached entry point."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from psplat.data import scene_writer
from psplat.data.pseudo_masks import make_pseudo_masks
from psplat.data.scene_reader import default_split
from psplat.data.synthetic.camera import camera_path, intrinsics
from psplat.data.synthetic.config import CLASSES, GENERATOR_VERSION, SyntheticSceneConfig
from psplat.data.synthetic.layout import Layout, build_layout
from psplat.data.synthetic.materials import shade
from psplat.data.synthetic.raycast import cast_rays


@dataclass
class SyntheticScene:
    """In-memory generated scene (F frames of H x W)."""

    config: SyntheticSceneConfig
    layout: Layout
    K: np.ndarray  # [3, 3]
    c2w: np.ndarray  # [F, 4, 4]
    images: np.ndarray  # [F, H, W, 3] uint8
    depths: np.ndarray  # [F, H, W] float32 metres (noisy, holes = 0)
    gt_semantic: np.ndarray  # [F, H, W] int64
    gt_instance: np.ndarray  # [F, H, W] int64
    pseudo_semantic: np.ndarray  # [F, H, W] int64
    pseudo_instance: np.ndarray  # [F, H, W] int64

    @property
    def frame_names(self) -> list[str]:
        return [str(i) for i in range(len(self.c2w))]


def _sensor_depth(z: np.ndarray, config: SyntheticSceneConfig, rng: np.random.Generator) -> np.ndarray:
    """Clean z-depth [H, W] -> sensor-like depth: z^2-scaled noise, holes at discontinuities,
    optional blob holes and range limit."""
    out = z + config.sensor_depth_noise * z * z * rng.standard_normal(z.shape)
    if config.depth_edge_dropout > 0:
        pad = np.pad(z, 1, mode="edge")
        jump = np.max(np.abs(np.stack([pad[1:-1, 2:], pad[1:-1, :-2], pad[2:, 1:-1], pad[:-2, 1:-1]]) - z),
                      axis=0)
        edge = jump > 0.05 + 0.05 * z
        out[edge & (rng.random(z.shape) < config.depth_edge_dropout)] = 0.0
    if config.depth_hole_rate > 0:
        out[_blobs(z.shape, config.depth_hole_rate, rng)] = 0.0
    if config.depth_max_m > 0:
        out[z > config.depth_max_m] = 0.0
    return out.astype(np.float32)


def _blobs(shape: tuple[int, int], share: float, rng: np.random.Generator, cell_px: float = 10.0) -> np.ndarray:
    """-> [H, W] bool, `share` of the pixels in smooth blobs (thresholded upsampled noise)."""
    h, w = shape
    coarse = rng.standard_normal((int(np.ceil(h / cell_px)) + 2, int(np.ceil(w / cell_px)) + 2))
    field = cv2.resize(coarse.astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    return field > np.quantile(field, 1.0 - share)


def exposure_gains(config: SyntheticSceneConfig, test: set[int]) -> np.ndarray:
    """-> [F, 3] per-frame RGB gains: exposure x white balance on training frames, 1 on held-out."""
    gains = np.ones((config.num_frames, 3))
    if config.exposure_std > 0:
        for i in range(config.num_frames):
            if i not in test:
                rng = np.random.default_rng([int(config.seed), 17, i])
                gains[i] = np.exp(config.exposure_std * rng.standard_normal()
                                  + config.exposure_std / 3 * rng.standard_normal(3))
    return gains


def render_frame(layout: Layout, c2w: np.ndarray, config: SyntheticSceneConfig, gain=(1.0, 1.0, 1.0)):
    """-> (rgb [H, W, 3] uint8, z-depth [H, W] float64 (clean), semantic [H, W], instance [H, W]).

    gain: [3] exposure x white balance applied to the colour before quantisation."""
    h, w, ss = config.height, config.width, config.supersample
    K = intrinsics(config)
    depth, prim, _ = cast_rays(layout, c2w, K, h, w)
    # Colour: ss x ss sub-pixel rays per pixel, box-filtered (continuous coordinates scale by ss).
    K_ss = K.copy()
    K_ss[:2] *= ss
    _, prim_ss, pts_ss = cast_rays(layout, c2w, K_ss, h * ss, w * ss)
    rgb = shade(layout, prim_ss.ravel(), pts_ss.reshape(-1, 3), eye=c2w[:3, 3],
                specular=config.specular).reshape(h, ss, w, ss, 3).mean((1, 3))
    rgb = np.clip(np.round(rgb * np.asarray(gain) * 255), 0, 255).astype(np.uint8)
    return rgb, depth, layout.class_id[prim], layout.instance_id[prim]


def generate_scene(config: SyntheticSceneConfig | None = None) -> SyntheticScene:
    """Render every frame of the scene described by config (pure function of config)."""
    config = config or SyntheticSceneConfig()
    layout = build_layout(config.seed)
    poses = camera_path(config)
    _, test = default_split([str(i) for i in range(len(poses))])
    gains = exposure_gains(config, {int(name) for name in test})
    frames = [render_frame(layout, c2w, config, gains[i]) for i, c2w in enumerate(poses)]
    gt_sem = np.stack([f[2] for f in frames]).astype(np.int64)
    gt_inst = np.stack([f[3] for f in frames]).astype(np.int64)
    depths = np.stack([_sensor_depth(f[1], config, np.random.default_rng([int(config.seed), 13, i]))
                       for i, f in enumerate(frames)])
    pseudo = [make_pseudo_masks(gt_sem[i], gt_inst[i], CLASSES, config.mask_noise, config.seed, i)
              for i in range(len(frames))]
    return SyntheticScene(config, layout, intrinsics(config), poses,
                          np.stack([f[0] for f in frames]), depths, gt_sem, gt_inst,
                          np.stack([p[0] for p in pseudo]), np.stack([p[1] for p in pseudo]))


def write_synthetic_scene(scene: SyntheticScene, root: str | Path) -> Path:
    """Write an in-memory scene in the ScanNet layout (plus synthetic_config.json for provenance)."""
    root = Path(root)
    if root.exists() and any(root.iterdir()):
        # Frames of an older, longer scene would survive and be read as part of this one.
        raise FileExistsError(f"{root} is not empty: write the scene into a new or empty folder")
    root.mkdir(parents=True, exist_ok=True)
    scene_writer.write_intrinsics(root, scene.K)
    scene_writer.write_classes(root, CLASSES)
    names = scene.frame_names
    train, test = default_split(names)
    scene_writer.write_splits(root, train, test)
    for i, name in enumerate(names):
        scene_writer.write_frame(root, name, color=scene.images[i], depth=scene.depths[i],
                                 c2w=scene.c2w[i], pseudo_semantic=scene.pseudo_semantic[i],
                                 pseudo_instance=scene.pseudo_instance[i],
                                 gt_semantic=scene.gt_semantic[i], gt_instance=scene.gt_instance[i])
    (root / "synthetic_config.json").write_text(json.dumps(
        {"version": GENERATOR_VERSION, "digest": scene.config.digest(),
         "config": dataclasses.asdict(scene.config)}, indent=1, sort_keys=True))
    return root


def ensure_synthetic_scene(cache_dir: str | Path, **config) -> Path:
    """Generate the scene for these config overrides into cache_dir/<config hash>/ unless present.

    Written into a temporary sibling folder and renamed into place, so a folder under its final
    name is always complete; concurrent callers race harmlessly (the loser discards its copy).
    """
    cfg = SyntheticSceneConfig.from_overrides(**config)
    cache_dir = Path(cache_dir)
    final = cache_dir / cfg.digest()
    if final.is_dir():
        return final
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{cfg.digest()}-", dir=cache_dir))
    try:
        write_synthetic_scene(generate_scene(cfg), tmp)
        try:
            os.rename(tmp, final)
        except OSError:
            if not final.is_dir():  # a real failure, not a lost race
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final
