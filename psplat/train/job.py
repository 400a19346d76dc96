"""`python train.py ...` lands here: build the parts from the config, fit, evaluate, export."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from psplat.core.registry import instantiate
from psplat.core.viz import log_panel
from psplat.data import SceneData
from psplat.data.readers import log_depth_state, read_scene
from psplat.data.readers.init_points import initial_points
from psplat.eval import METRIC_KEYS
from psplat.eval.config import EvalConfig
from psplat.eval.table import format_summary
from psplat.heads import build_heads as _build  # job.build_heads(cfg, scene) wraps it
from psplat.losses.criterion import Criterion, WarpConfig
from psplat.mask_repair import repair
from psplat.model.appearance import build_appearance, prepare_appearance
from psplat.model.module import PanopticSplatting
from psplat.predict.pipeline import evaluate_run
from psplat.train.checkpoints import AtomicCheckpointIO, check_resume
from psplat.train.config_checks import check_scene, validate_config
from psplat.train.datamodule import SceneDataModule
from psplat.train.divergence import DivergenceGuard
from psplat.train.progress import progress_callbacks, quiet_third_party
from psplat.train.run_dir import enable_crash_traces, prepare_run_dir, write_metrics

log = logging.getLogger("psplat")


# ---------------------------------------------------------------------- building blocks
def load_scene_from_config(cfg: DictConfig) -> SceneData:
    """Read the scene with the reader `data.reader._target_` names (conf/data/<layout>.yaml; the
    synthetic layout's reader generates its scene first), then repair its training pseudo masks
    as `mask_repair` says (conf/mask_repair/)."""
    scene = read_scene(cfg.data)
    log_depth_state(scene)
    repair(scene, cfg.get("mask_repair"))
    return scene


def scene_scale_of(c2w: torch.Tensor) -> float:
    """1.1 x the largest camera distance from the cameras' centroid (3DGS's 'cameras extent')."""
    centers = c2w[:, :3, 3]
    return float(1.1 * (centers - centers.mean(0)).norm(dim=-1).max().clamp_min(0.1))


def build_base(cfg: DictConfig):
    """conf/base/<name>.yaml: `base.params` is the base's constructor call (Hydra `_target_`)."""
    return instantiate(cfg.base.params, "base.params")


def build_rasterizer(cfg: DictConfig, primitive: str = "3dgs"):
    """conf/rasterizer/<name>.yaml: one `for_<primitive>` node per primitive the backend draws."""
    node = cfg.rasterizer.get(f"for_{primitive}")
    if node is None:
        drawn = sorted(k[len("for_"):] for k in cfg.rasterizer if str(k).startswith("for_"))
        raise ValueError(f"rasterizer={cfg.rasterizer.get('name')} draws {drawn} primitives, not "
                         f"'{primitive}' (no rasterizer.for_{primitive} in conf/rasterizer/)")
    return instantiate(node, f"rasterizer.for_{primitive}")


def check_compatible(base, rasterizer, name: str | None = None) -> None:
    """name: the base's option (`base=<name>`, cfg.base.name) for the message; else its class."""
    if base.primitive not in rasterizer.primitives:
        name = name or type(base).__name__
        raise ValueError(f"base={name} draws '{base.primitive}' primitives, but this "
                         f"rasterizer supports {sorted(rasterizer.primitives)}; pick another rasterizer or base")


def build_densifier(cfg: DictConfig):
    """conf/densify/<name>.yaml at `base.densify`: the densifier's constructor call (Hydra
    `_target_`); densify=none (`enabled: false`, no `_target_`) -> None."""
    node = cfg.base.get("densify")
    if node is None or not node.get("enabled", True):
        return None
    return instantiate(node, "base.densify")


def build_heads(cfg: DictConfig, scene) -> dict:
    return _build(cfg.get("head"), scene, int(cfg.seed), cfg.get("loss"))


def build_logger(cfg: DictConfig, run_dir: Path):
    """conf/logger/<name>.yaml: the logger's factory (Hydra `_target_`, psplat/train/loggers.py), called
    with run_dir= and cfg=; logger=none (no `_target_`) -> False (Lightning: no logger)."""
    node = cfg.get("logger")
    if node is None or "_target_" not in node:
        return False
    return instantiate(node, "logger", run_dir=run_dir, cfg=cfg)


def run_dir_of(cfg: DictConfig) -> Path:
    if cfg.get("output_dir"):
        return Path(cfg.output_dir)
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except ValueError:  # not under @hydra.main (e.g. a test composing the config)
        return Path("outputs/untitled")


def build_geometry(cfg: DictConfig):
    """The base and a rasterizer that can draw it; fails fast (before any data is read)."""
    base = build_base(cfg)
    rasterizer = build_rasterizer(cfg, base.primitive)
    check_compatible(base, rasterizer, cfg.base.get("name"))
    return base, rasterizer


def build_module(cfg: DictConfig, scene, base=None, rasterizer=None):
    if base is None or rasterizer is None:
        base, rasterizer = build_geometry(cfg)
    heads = build_heads(cfg, scene)
    module = PanopticSplatting(
        base=base, rasterizer=rasterizer, heads=heads,
        criterion=build_criterion(cfg, heads), densifier=build_densifier(cfg), max_steps=cfg.trainer.max_steps,
        means_lr_final_ratio=cfg.trainer.means_lr_final_ratio,
        background=tuple(cfg.trainer.background), panel_frames=eval_config_of(cfg).panel_frames,
        appearance=build_appearance(cfg.get("appearance"), scene.num_frames, scene.train_ids))
    init_scene = prepare_appearance(module.appearance, scene, seed=cfg.seed)  # exposure-normalised colours
    points, colors = initial_points(init_scene, cfg.data.init, seed=cfg.seed)  # depth, sparse or random
    module.init_gaussians(points, colors, scene_scale_of(scene.c2w[scene.train_ids]))
    return module


def build_criterion(cfg: DictConfig, heads=None):
    """conf/loss -> the criterion (every loss weight, the warp term's options); with the run's
    heads, a warp term whose head (loss.warp.head) is missing fails here, before training."""
    criterion = Criterion(OmegaConf.to_container(cfg.loss.weights, resolve=True), ssim_lambda=cfg.loss.ssim_lambda,
                          warp=WarpConfig.from_mapping(OmegaConf.to_container(cfg.loss.warp, resolve=True)))
    if heads is not None:
        criterion.check_heads(heads)
    return criterion


def eval_config_of(cfg: DictConfig):
    """conf/eval + the data's image size -> the evaluation's typed config (all it ever sees)."""
    return EvalConfig.from_mapping(cfg.get("eval"), image_size=cfg.data.get("image_size"))


def build_trainer(cfg: DictConfig, run_dir: Path, logger) -> L.Trainer:
    from lightning.pytorch.callbacks import ModelCheckpoint

    quiet_third_party()  # a clean run log: no Lightning advice, banners or deprecation noise
    t = cfg.trainer
    ckpt = ModelCheckpoint(dirpath=str(run_dir / "checkpoints"), save_last=True,
                           every_n_train_steps=t.checkpoint_every, save_top_k=0)
    return L.Trainer(
        max_steps=t.max_steps, accelerator=t.accelerator, devices=1, logger=logger,
        # the divergence guard runs before checkpointing: a diverged step is never saved
        callbacks=[DivergenceGuard(cfg), ckpt, *progress_callbacks(t.progress_bar)],
        plugins=[AtomicCheckpointIO()],  # a failed save keeps the previous checkpoint
        log_every_n_steps=t.log_every, check_val_every_n_epoch=None,
        val_check_interval=t.val_every, num_sanity_val_steps=0, enable_progress_bar=t.progress_bar,
        enable_model_summary=False, default_root_dir=str(run_dir), deterministic=False)


# ---------------------------------------------------------------------- the job
def train(cfg: DictConfig) -> dict[str, float]:
    """Fit on the training frames, evaluate the held-out frames, export; returns metrics."""
    validate_config(cfg)  # bad values fail here, naming the key
    enable_crash_traces()  # a crash in a native kernel prints every thread's Python stack
    torch.set_num_threads(int(cfg.trainer.num_threads) or torch.get_num_threads())
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    run_dir = prepare_run_dir(run_dir_of(cfg))  # writable; an earlier run's results removed
    base, rasterizer = build_geometry(cfg)
    scene = load_scene_from_config(cfg)
    log.info("scene %s: %d frames (%d train / %d test), %dx%d, %d classes", scene.root, scene.num_frames,
             len(scene.train_ids), len(scene.test_ids), scene.width, scene.height, scene.classes.num_classes)
    check_scene(cfg, scene)
    module = build_module(cfg, scene, base, rasterizer)
    check_resume(cfg, module)  # a bad resume= checkpoint fails here, before Lightning reads it
    logger = build_logger(cfg, run_dir)
    try:
        trainer = build_trainer(cfg, run_dir, logger)
        reset_peak_memory()
        t0 = time.perf_counter()
        ckpt_path = cfg.get("resume")
        datamodule = SceneDataModule(scene, val_frames=cfg.data.val_frames,
                                     neighbour_offsets=module.criterion.neighbour_offsets(module.heads))
        trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
        wall = time.perf_counter() - t0
        metrics, panels = evaluate_run(module, scene, run_dir, eval_config_of(cfg))
        metrics["train/wall_s"] = wall
        metrics["train/steps"] = float(trainer.global_step)
        metrics["train/step_ms"] = module.median_step_ms()
        metrics["train/peak_mem_mb"] = peak_memory_mb(module.device)
        metrics["gaussians/count"] = float(module.store.num_gaussians)
        if logger:
            log_final(logger, metrics, panels, trainer.global_step)
        print_summary(metrics, run_dir)
        write_metrics(run_dir, metrics)  # atomically, last: only a finished run has one
        return metrics
    finally:
        # One crashed job of a multirun must not poison the next one's W&B run.
        if type(logger).__name__ == "WandbLogger":
            import wandb

            wandb.finish()


def reset_peak_memory() -> None:
    """Start a run's peak-memory count afresh (jobs of an in-process multirun share a process)."""
    if torch.cuda.is_available():
        torch.cuda.reset_peak_memory_stats()
    try:  # Linux: "5" resets the process's peak RSS (VmHWM)
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def peak_memory_mb(device: torch.device) -> float:
    """Peak GPU memory allocated on CUDA; otherwise the process's peak RSS since the reset."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def log_final(logger, metrics: dict[str, float], panels: dict, step: int) -> None:
    """Final metrics, panels with ground truth, and (W&B) a summary table of renders vs pseudo masks."""
    from lightning.pytorch.loggers import WandbLogger

    logger.log_metrics(dict(metrics), step=step)
    for key, img in panels.items():
        log_panel(logger, key, img, step)
    if isinstance(logger, WandbLogger):
        rows = [[src] + [metrics.get(f"{pre}/{k}") for k in METRIC_KEYS]
                for src, pre in (("renders", "test"), ("pseudo masks", "pseudo")) if f"{pre}/pq" in metrics]
        if rows:
            logger.log_table(key="test/summary", columns=["source", *METRIC_KEYS], data=rows)
        logger.experiment.summary.update(dict(metrics))


def print_summary(metrics: dict[str, float], run_dir: Path) -> None:
    print(format_summary(metrics))
    print(f"outputs: {run_dir}")
