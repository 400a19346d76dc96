"""Open a finished run folder (or one of its checkpoints) as (cfg, scene, module).

The viewer, `psplat.tools.edit`, `psplat.tools.export_objects` and `psplat.tools.render` all load runs through
`load_run`, which is built only on `psplat.train.job.build_module(cfg, scene)` and the Lightning
checkpoint, so a refactor of the training code breaks one place.

Run folder layout read here: `.hydra/config.yaml` (the composed config) and
`checkpoints/last.ckpt` (or the newest `*.ckpt`), and `object_groups.pt` when the evaluation
grouped the instance queries into objects (`eval.gaussian_grouping`).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from psplat.predict.grouping import QueryGroups
from psplat.predict.pipeline import export_ply
from psplat.tools.config_upgrade import upgrade
from psplat.train.job import build_module, load_scene_from_config

CONFIG = Path(".hydra") / "config.yaml"
log = logging.getLogger("psplat")


@dataclass
class Run:
    """A loaded run; unpacks as `cfg, scene, module = load_run(path)`."""

    cfg: DictConfig
    scene: Any  # psplat.data.SceneData
    module: Any  # psplat.model.module.PanopticSplatting, in eval mode
    run_dir: Path
    checkpoint: Path
    # psplat.predict.grouping.QueryGroups: how the run's evaluation grouped the instance queries into
    # objects (<run>/object_groups.pt); None = each query is an object (grouping off, or no file)
    groups: Any = None

    def __iter__(self):
        return iter((self.cfg, self.scene, self.module))


def resolve_run(path: str | Path) -> tuple[Path, Path]:
    """A run folder or a checkpoint file -> (run folder, checkpoint file)."""
    path = Path(path)
    if path.is_file():
        if path.suffix != ".ckpt":
            raise ValueError(f"{path}: expected a run folder or a .ckpt checkpoint file")
        run_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
        return run_dir, path
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: no such run folder or checkpoint")
    ckpt = path / "checkpoints" / "last.ckpt"
    if not ckpt.is_file():
        found = sorted((path / "checkpoints").glob("*.ckpt"), key=lambda p: p.stat().st_mtime)
        if not found:
            raise FileNotFoundError(f"{path}: no checkpoints/last.ckpt (nor any checkpoints/*.ckpt); "
                                    "is this a finished run folder?")
        ckpt = found[-1]
    return path, ckpt


def load_config(run_dir: Path) -> DictConfig:
    cfg_path = run_dir / CONFIG
    if not cfg_path.is_file():
        raise FileNotFoundError(f"{cfg_path}: the run's composed config is missing (Hydra writes it; "
                                "a run made without Hydra needs OmegaConf.save(cfg, that path))")
    return OmegaConf.load(cfg_path)


def load_run(path: str | Path, device: str | torch.device | None = None) -> Run:
    """Run folder or checkpoint -> Run(cfg, scene, module, ...), the module in eval mode.

    device: None = CUDA when the run's rasterizer needs it (gsplat), else the CPU.
    """
    run_dir, ckpt_path = resolve_run(path)
    cfg = upgrade(load_config(run_dir))  # a folder saved with an older config layout: converted once, here
    scene = load_scene_from_config(cfg)
    module = build_module(cfg, scene)
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    if "state_dict" not in ckpt:
        raise ValueError(f"{ckpt_path}: not a Lightning checkpoint (no 'state_dict')")
    module.on_load_checkpoint(ckpt)  # resizes the Gaussian store to the checkpoint's count
    module.load_state_dict(ckpt["state_dict"])
    if device is None:
        device = "cuda" if cfg.rasterizer.name == "gsplat" else "cpu"
    module = module.to(device).eval()
    return Run(cfg, scene, module, run_dir, ckpt_path, load_groups(run_dir, module))


def load_groups(run_dir: Path, module):
    """<run>/object_groups.pt (written by the run's evaluation) -> QueryGroups, or None when the
    file is absent, the module has no instance head, or the file belongs to another checkpoint
    (then a warning says so and the queries are the objects)."""
    path = Path(run_dir) / QueryGroups.FILE
    if not path.is_file() or "instance" not in module.heads:
        return None
    try:
        return QueryGroups.load(path, module.store.num_gaussians, module.heads["instance"].num_queries)
    except ValueError as err:
        log.warning("%s", err)
        return None


def save_run(run: Run, out_dir: str | Path, note: dict | None = None) -> Path:
    """Write `run` (e.g. after an edit) as a new run folder: config, checkpoint, PLY.

    The checkpoint holds the state dict and psplat's extras only (no optimizer state), which is
    all `load_run` needs; `note` goes to `edit.json` (what was done to the source run).
    """
    out = Path(out_dir)
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    (out / CONFIG).parent.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(run.cfg, out / CONFIG)
    ckpt: dict = {"state_dict": {k: v.detach().cpu() for k, v in run.module.state_dict().items()}}
    run.module.on_save_checkpoint(ckpt)
    # The densifier's per-Gaussian statistics no longer match an edited store's rows.
    ckpt.get("psplat", {})["densifier_state"] = None
    torch.save(ckpt, out / "checkpoints" / "last.ckpt")
    if run.groups is not None:  # the objects keep their ids in the new folder; before the PLY, which reads them
        run.groups.save(out / run.groups.FILE, run.module.store.num_gaussians,
                        run.module.heads["instance"].num_queries)
    export_ply(run.module, out / "point_cloud.ply")
    if note is not None:
        (out / "edit.json").write_text(json.dumps(note, indent=1))
    return out
