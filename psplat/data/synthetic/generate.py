"""Rendering every frame of a config, writing it in the ScanNet layout, and the cached entry point."""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from psplat.data import scene_writer
from psplat.data.pseudo_masks import make_pseudo_masks
from psplat.data.scene_reader import default_split
from psplat.data.synthetic.camera import intrinsics
from psplat.data.synthetic.config import CLASSES, GENERATOR_VERSION, SyntheticSceneConfig
from psplat.data.synthetic.house import FramePlan, frame_plan
from psplat.data.synthetic.layout import Layout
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
    plan: FramePlan | None = None  # rooms and walk (layout is plan.layouts[0])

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

    c2w: [4, 4] camera-to-room (layout coordinates).
    gain: [3] exposure x white balance applied to the colour before quantisation."""
    h, w, ss = config.height, config.width, config.supersample
    K = intrinsics(config)
    depth, prim, pts = cast_rays(layout, c2w, K, h, w)
    if ss == 1:  # the colour rays are the label rays: cast once
        prim_ss, pts_ss = prim, pts
    else:  # colour: ss x ss sub-pixel rays per pixel, box-filtered (coordinates scale by ss)
        K_ss = K.copy()
        K_ss[:2] *= ss
        _, prim_ss, pts_ss = cast_rays(layout, c2w, K_ss, h * ss, w * ss)
    rgb = shade(layout, prim_ss.ravel(), pts_ss.reshape(-1, 3), eye=c2w[:3, 3],
                specular=config.specular).reshape(h, ss, w, ss, 3).mean((1, 3))
    rgb = np.clip(np.round(rgb * np.asarray(gain) * 255), 0, 255).astype(np.uint8)
    return rgb, depth, layout.class_id[prim], layout.instance_id[prim]


@dataclass
class FrameData:
    """One generated frame, as written: colour, sensor depth, ground truth and pseudo masks."""

    rgb: np.ndarray  # [H, W, 3] uint8
    depth: np.ndarray  # [H, W] float32 metres (noisy, holes = 0)
    gt_semantic: np.ndarray  # [H, W] int64
    gt_instance: np.ndarray  # [H, W] int64
    pseudo_semantic: np.ndarray  # [H, W] int64
    pseudo_instance: np.ndarray  # [H, W] int64


def make_frame(plan: FramePlan, config: SyntheticSceneConfig, gains: np.ndarray, i: int) -> FrameData:
    """Frame i of the scene (a pure function of config and i). gains: [F, 3] (exposure_gains)."""
    k = int(plan.room[i])
    rgb, z, sem, inst = render_frame(plan.layouts[k], plan.c2w_room[i], config, gains[i])
    sem, inst = sem.astype(np.int64), inst.astype(np.int64)
    depth = _sensor_depth(z, config, np.random.default_rng([int(config.seed), 13, i]))
    ps_sem, ps_inst = make_pseudo_masks(sem, inst, CLASSES, config.mask_noise, config.seed, i)
    return FrameData(rgb, depth, sem, inst, ps_sem, ps_inst)


def _test_frames(config: SyntheticSceneConfig) -> set[int]:
    _, test = default_split([str(i) for i in range(config.num_frames)])
    return {int(name) for name in test}


def generate_scene(config: SyntheticSceneConfig | None = None) -> SyntheticScene:
    """Render every frame of the scene described by config into memory (pure function of config).

    Holds every frame at once: for small scenes and tests; `ensure_synthetic_scene` streams."""
    config = config or SyntheticSceneConfig()
    plan = frame_plan(config)
    gains = exposure_gains(config, _test_frames(config))
    frames = [make_frame(plan, config, gains, i) for i in range(config.num_frames)]
    stack = lambda key: np.stack([getattr(f, key) for f in frames])  # noqa: E731
    return SyntheticScene(config, plan.layouts[0], intrinsics(config), plan.c2w, stack("rgb"),
                          stack("depth"), stack("gt_semantic"), stack("gt_instance"),
                          stack("pseudo_semantic"), stack("pseudo_instance"), plan)


def _write_frame(root: Path, name: str, c2w: np.ndarray, frame: FrameData) -> None:
    scene_writer.write_frame(root, name, color=frame.rgb, depth=frame.depth, c2w=c2w,
                             pseudo_semantic=frame.pseudo_semantic, pseudo_instance=frame.pseudo_instance,
                             gt_semantic=frame.gt_semantic, gt_instance=frame.gt_instance)


def _write_header(root: Path, K: np.ndarray, names: list[str]) -> None:
    scene_writer.write_intrinsics(root, K)
    scene_writer.write_classes(root, CLASSES)
    train, test = default_split(names)
    scene_writer.write_splits(root, train, test)


def _write_provenance(root: Path, config: SyntheticSceneConfig) -> None:
    options = dataclasses.asdict(config)
    if config.layout == "room":  # the default room's files stay byte-identical to earlier ones
        options.pop("layout")
        options.pop("rooms")
    (root / "synthetic_config.json").write_text(json.dumps(
        {"version": GENERATOR_VERSION, "digest": config.digest(), "config": options},
        indent=1, sort_keys=True))


def write_synthetic_scene(scene: SyntheticScene, root: str | Path) -> Path:
    """Write an in-memory scene in the ScanNet layout (plus synthetic_config.json for provenance)."""
    root = Path(root)
    if root.exists() and any(root.iterdir()):
        # Frames of an older, longer scene would survive and be read as part of this one.
        raise FileExistsError(f"{root} is not empty: write the scene into a new or empty folder")
    root.mkdir(parents=True, exist_ok=True)
    names = scene.frame_names
    _write_header(root, scene.K, names)
    for i, name in enumerate(names):
        _write_frame(root, name, scene.c2w[i], FrameData(
            scene.images[i], scene.depths[i], scene.gt_semantic[i], scene.gt_instance[i],
            scene.pseudo_semantic[i], scene.pseudo_instance[i]))
    _write_provenance(root, scene.config)
    return root


# Pool workers build the plan once (their own copy, whatever the start method).
_WORKER: dict = {}


def _worker_init(config: SyntheticSceneConfig, root: str) -> None:
    _WORKER.update(config=config, root=Path(root), plan=frame_plan(config),
                   gains=exposure_gains(config, _test_frames(config)))


def _worker_frame(i: int) -> int:
    w = _WORKER
    _write_frame(w["root"], str(i), w["plan"].c2w[i], make_frame(w["plan"], w["config"], w["gains"], i))
    return i


#: scenes with fewer pixels in all (frames x width x height) are generated in-process: starting
#: worker processes (each imports psplat) costs more than it saves on the default room
PARALLEL_MIN_PIXELS = 50_000_000


def default_workers() -> int:
    """The CPUs this process may run on (1 under `taskset -c 0`, as heavy jobs are run)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def stream_synthetic_scene(config: SyntheticSceneConfig, root: str | Path, workers: int | None = None,
                           progress: bool = True) -> Path:
    """Render and write the scene frame by frame (memory: one frame per worker), with a
    progress bar; the files are the same as write_synthetic_scene(generate_scene(config)).

    workers: processes rendering frames; None = `default_workers()` for large scenes
    (PARALLEL_MIN_PIXELS) and this process alone for small ones."""
    root = Path(root)
    if root.exists() and any(root.iterdir()):
        raise FileExistsError(f"{root} is not empty: write the scene into a new or empty folder")
    root.mkdir(parents=True, exist_ok=True)
    n = int(config.num_frames)
    _write_header(root, intrinsics(config), [str(i) for i in range(n)])
    if workers is None:
        workers = default_workers() if n * config.width * config.height >= PARALLEL_MIN_PIXELS else 1
    workers = max(int(workers), 1)
    bar = tqdm(total=n, desc=f"synthetic scene {config.digest()} ({config.width}x{config.height}, "
                             f"{workers} worker{'s' if workers > 1 else ''})",
               unit="frame", disable=not progress, mininterval=2.0, file=sys.stderr)
    with bar:
        if workers == 1:
            _worker_init(config, str(root))
            try:
                for i in range(n):
                    _worker_frame(i)
                    bar.update(1)
            finally:
                _WORKER.clear()
        else:
            # fork: spawn would re-run a caller's unguarded script in every worker (and hang the
            # pool); the workers run numpy and cv2 only, never torch, whose OpenMP pool a fork
            # must not touch.  spawn only where there is no fork.
            methods = multiprocessing.get_all_start_methods()
            ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
            with ctx.Pool(workers, initializer=_worker_init, initargs=(config, str(root))) as pool:
                for _ in pool.imap_unordered(_worker_frame, range(n), chunksize=4):
                    bar.update(1)
    _write_provenance(root, config)
    return root


def ensure_synthetic_scene(cache_dir: str | Path, workers: int | None = None, progress: bool = True,
                           **config) -> Path:
    """Generate the scene for these config overrides into cache_dir/<config hash>/ unless present
    (streamed frame by frame with a progress bar: `stream_synthetic_scene`).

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
        stream_synthetic_scene(cfg, tmp, workers=workers, progress=progress)
        try:
            os.rename(tmp, final)
        except OSError:
            if not final.is_dir():  # a real failure, not a lost race
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final
