"""The LightningModule: the loop. One training step = render, criterion, backward, step, densify.

Data flow of a step:
    base.activate -> rasterizer.project -> channels of the visible Gaussians (rgb | base | heads,
    psplat/core/channels.py) -> one rasterizer.render -> criterion (psplat/losses/criterion.py: every
    term and weight, the warp term's neighbour render) -> backward -> Adam -> LR schedule -> densify
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from psplat.bases.base import GaussianBase
from psplat.bases.densify import Densifier
from psplat.bases.store import EntryOptimizer, GaussianStore, adam_flags
from psplat.core.cameras import Camera
from psplat.core.channels import pack, unpack
from psplat.core.viz import log_panel, view_panel
from psplat.heads.base import Head
from psplat.losses.criterion import Criterion
from psplat.losses.photometric import psnr


class PanopticSplatting(L.LightningModule):
    def __init__(self, base: GaussianBase, rasterizer, heads: dict[str, Head] | None = None,
                 criterion: Criterion | None = None, densifier: Densifier | None = None,
                 max_steps: int = 1000, means_lr_final_ratio: float = 0.01,
                 background: tuple[float, float, float] = (0, 0, 0), panel_frames: int = 2,
                 appearance: nn.Module | None = None):
        super().__init__()
        # Manual optimisation: one Adam over every store entry (a group each), stepped by hand
        # so the densifier can edit tensors and moments between steps.
        self.automatic_optimization = False
        self.base = base
        self.rasterizer = rasterizer
        self.heads = nn.ModuleDict(heads or {})
        self.store = GaussianStore()
        self.criterion = criterion or Criterion({"rgb": 1.0})
        self.densifier = densifier
        self.max_steps = max_steps
        self.means_lr_final_ratio = means_lr_final_ratio
        self.register_buffer("background", torch.tensor(background, dtype=torch.float32))
        self.scene_scale = 1.0
        self._store_optimizers: dict[str, EntryOptimizer] = {}  # per-entry views of the Adam
        self.panel_frames = panel_frames
        self.step_seconds: list[float] = []
        # Per-image exposure compensation (psplat/model/appearance.py): training loss only.
        self.appearance = appearance

    # ------------------------------------------------------------------ setup
    def init_gaussians(self, points: Tensor, colors: Tensor, scene_scale: float) -> None:
        """points [P, 3], colors [P, 3]: the back-projected RGB-D cloud of the training frames."""
        self.scene_scale = float(scene_scale)
        for name, init in self.base.init_params(points, colors, scene_scale).items():
            self.store.add(name, init.value, init.lr)
        # Heads attach one row per Gaussian, and a base may merge points (planar surfels), so
        # they start from the base's centres rather than the raw cloud.
        centres = self.store.params["means"].detach()
        for head in self.heads.values():
            for name, init in head.init_params(centres).items():
                self.store.add(name, init.value, init.lr)
        if self.densifier is not None:
            self.densifier.initialize(scene_scale)

    @property
    def params(self):
        return self.store.params

    def configure_optimizers(self):
        """One Adam (fused where torch has it): a parameter group per store entry, then the
        heads' networks and the appearance model (their own lr, torch's default eps).

        The per-entry views in `_store_optimizers` are what the densifier edits."""
        opt, self._store_optimizers = self.store.make_optimizer(self._network_groups())
        return [opt], self._lr_schedulers(opt)

    def _network_groups(self) -> list[dict]:
        """Adam groups of the heads' and the appearance model's own parameters (not per
        Gaussian), eps 1e-8 as their separate Adams had before."""
        groups = [{"params": list(h.parameters()), "lr": h.lr, "eps": 1e-8}
                  for h in self.heads.values() if list(h.parameters())]
        if self.appearance is not None and list(self.appearance.parameters()):
            groups.append({"params": list(self.appearance.parameters()),
                           "lr": self.appearance.lr, "eps": 1e-8})
        return groups

    def _lr_schedulers(self, opt: torch.optim.Optimizer) -> list:
        """Means' LR: exponential decay from its initial value to x means_lr_final_ratio at max_steps
        (3DGS's schedule), stepped once per training step; every other group keeps its rate."""
        if "means" not in self._store_optimizers:
            return []
        ratio, steps = self.means_lr_final_ratio, max(self.max_steps, 1)

        def decay(k: int) -> float:
            return ratio ** min(k / steps, 1.0)

        means = self._store_optimizers["means"].group
        lambdas = [decay if i == means else _constant for i in range(len(opt.param_groups))]
        return [torch.optim.lr_scheduler.LambdaLR(opt, lambdas)]

    # ------------------------------------------------------------------ rendering
    @staticmethod
    def camera_of(view: dict) -> Camera:
        h, w = view["image"].shape[:2]
        return Camera.from_c2w(view["c2w"], view["K"], w, h)

    def render(self, view: dict, heads: tuple[str, ...] | None = None) -> dict[str, Any]:
        """Render every channel group of one view in one compositing pass (`heads`: a subset).

        Returns maps: rgb [H,W,3], depth [H,W], alpha [H,W], each head's decoded maps, and
        `projection` (for densification).
        """
        geom = self.base.activate(self.params)
        cam = self.camera_of(view)
        proj = self.rasterizer.project(geom.means, geom.quats, geom.scales, geom.opacities, cam)
        groups = [("rgb", self.base.view_colors(geom, proj))]
        groups += list(self.base.extra_channels(geom, proj).items())
        for key, head in self.heads.items():
            if heads is None or key in heads:
                groups.append((key, head.gaussian_channels(self.params, geom, proj.ids)))
        channels, bg, layout = pack(groups, self.background)
        out = self.rasterizer.render(proj, channels, background=bg)
        maps: dict[str, Any] = {"depth": out.depth, "alpha": out.alpha, "projection": proj}
        # Primitive-specific outputs (e.g. 2DGS normals and distortion) pass through as maps.
        for f in dataclasses.fields(out):
            if f.name not in ("channels", "depth", "alpha"):
                maps[f.name] = getattr(out, f.name)
        for key, blended in unpack(out.channels, layout).items():
            if key in self.heads:
                maps.update(self.heads[key].decode(blended))
            else:  # rgb and the base's own channels (e.g. surfel normals)
                maps[key] = blended
        if not self.training:  # predictions only: the heads' post-processing (Head.refine)
            for key, _ in groups:
                if key in self.heads:
                    self.heads[key].refine(maps)
        return maps

    def render_labels(self, view: dict, key: str, scale: float = 1.0) -> dict[str, Any]:
        """One head's channels of a view with the geometry held fixed: the warp term's neighbour.

        The projection runs without gradient, so the render's gradient reaches that head's own
        per-Gaussian channels (and its decoder) only, never the means, scales, rotations or
        opacities; and no RGB or base channels are blended. scale < 1 renders at that fraction
        of the view's resolution (intrinsics scaled to match; pixel centres stay at +0.5).
        Returns the head's decoded maps plus depth [h, w], alpha [h, w] and K [3, 3] of the
        render (no gradient through depth / alpha).
        """
        if not 0.0 < scale <= 1.0:
            raise ValueError(f"loss.warp.scale must be in (0, 1], got {scale}")
        h, w = view["image"].shape[:2]
        K = view["K"]
        if scale < 1.0:
            # A pixel-centre-at-+0.5 K maps the image rectangle [0, W] x [0, H]; scaling its
            # first two rows maps the same rectangle onto [0, w'] x [0, h'].
            h, w = max(1, round(h * scale)), max(1, round(w * scale))
            K = K.clone()
            K[0] = K[0] * (w / view["image"].shape[1])
            K[1] = K[1] * (h / view["image"].shape[0])
        with torch.no_grad():
            geom = self.base.activate(self.params)
            cam = Camera.from_c2w(view["c2w"], K, w, h)
            proj = self.rasterizer.project(geom.means, geom.quats, geom.scales, geom.opacities, cam)
        head = self.heads[key]
        channels = head.gaussian_channels(self.params, geom, proj.ids)
        out = self.rasterizer.render(proj, channels,
                                     background=torch.zeros(channels.shape[-1], dtype=channels.dtype,
                                                            device=channels.device))
        maps: dict[str, Any] = {"depth": out.depth, "alpha": out.alpha, "K": K}
        maps.update(head.decode(out.channels))
        return maps

    # ------------------------------------------------------------------ training
    def compute_losses(self, maps: dict, view: dict) -> tuple[Tensor, dict[str, Tensor]]:
        """(weighted total, unweighted terms) of one rendered view; see psplat/losses/criterion.py."""
        return self.criterion(maps, view, self.heads, self.base, render=self.render_labels,
                              step=self.global_step)

    def training_step(self, view: dict, batch_idx: int):
        t0 = time.perf_counter()
        step = self.global_step
        maps = self.render(view)
        if self.appearance is not None:  # this image's exposure, for the photometric loss only
            maps["rgb"] = self.appearance(maps["rgb"], view["index"], view["image"])
        total, terms = self.compute_losses(maps, view)
        if self.appearance is not None:
            total = total + self.appearance.regularizer()
        proj = maps["projection"]
        info = None
        if self.densifier is not None:
            info = Densifier.info(proj.means2d, proj.radii, proj.ids, proj.camera.width,
                                  proj.camera.height)
            self.densifier.pre_backward(self.params, self._store_optimizers, step, info)
        opts = self.optimizers()
        opts = opts if isinstance(opts, list) else [opts]
        self.manual_backward(total)
        # Lightning counts a global step per LightningOptimizer.step(): step the first through
        # Lightning and the rest raw, so one training step is one global step.
        opts[0].step()
        for opt in opts[1:]:
            opt.optimizer.step()
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        for sched in self._schedulers():
            sched.step()
        for head in self.heads.values():
            head.after_step()
        if self.densifier is not None:
            self.densifier.post_backward(self.params, self._store_optimizers, step, info)
            self.store.check_aligned()
        self.step_seconds.append(time.perf_counter() - t0)
        with torch.no_grad():
            train_psnr = psnr(maps["rgb"], view["image"])
        self.log_dict({f"train/{k}": v.detach() for k, v in terms.items()}, on_step=True)
        self.log("train/loss", total.detach(), prog_bar=True)
        self.log("train/psnr", train_psnr, prog_bar=True)
        self.log("gaussians/count", float(self.store.num_gaussians), prog_bar=True)
        return total.detach()

    def validation_step(self, view: dict, batch_idx: int):
        maps = self.render(view)
        val_psnr = psnr(maps["rgb"], view["image"])
        self.log("val/psnr", val_psnr, prog_bar=True, batch_size=1)
        # The same first held-out frames every time, so the panels show training progress.
        if batch_idx < self.panel_frames and self.logger:
            log_panel(self.logger, f"val/panel_{view['name']}", view_panel(maps, view), self.global_step)

    def _schedulers(self) -> list:
        s = self.lr_schedulers()
        return [] if s is None else (s if isinstance(s, list) else [s])

    def median_step_ms(self) -> float:
        # The first steps include one-off warm-up; the median is robust to them and to noise.
        return 1000.0 * statistics.median(self.step_seconds) if self.step_seconds else float("nan")

    # ------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["psplat"] = {"scene_scale": self.scene_scale,
                                "densifier_state": self.densifier.state if self.densifier else None}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # Densification changed the number of Gaussians: resize before the state dict loads.
        prefix = "store.params."
        shapes = {k[len(prefix):]: v.shape for k, v in checkpoint["state_dict"].items()
                  if k.startswith(prefix)}
        self.store.resize_to(shapes)
        if len(self.store.params):
            upgrade_optimizer_layout(checkpoint, list(self.store.params),
                                     adam_flags(self.store.param_groups()))
        extra = checkpoint.get("psplat", {})
        self.scene_scale = extra.get("scene_scale", self.scene_scale)
        if self.densifier is not None and extra.get("densifier_state") is not None:
            self.densifier.state = extra["densifier_state"]


def _constant(k: int) -> float:
    return 1.0


def upgrade_optimizer_layout(checkpoint: dict, entries: list[str], flags: dict) -> None:
    """Checkpoints written before the shared Adam (one Adam per store entry, then one for the
    heads, one for the appearance model) -> the one-optimizer layout, in place.

    The old states are concatenated group by group in the same order as
    configure_optimizers builds them (store entries, heads, appearance), parameter ids
    renumbered, so exp_avg / exp_avg_sq / step resume exactly; the means' LambdaLR state gets
    one base lr per group.  A checkpoint whose optimizer states fit neither layout is an
    error naming what was found.
    """
    states = checkpoint.get("optimizer_states")
    if not states or len(states) == 1:
        return  # already one optimizer (or weights only)
    names = [g.get("name") for s in states[:len(entries)] for g in s["param_groups"]]
    if names != entries or any(len(s["param_groups"]) != 1 for s in states[:len(entries)]):
        raise ValueError(
            f"checkpoint: {len(states)} optimizer states whose first groups are named {names}, "
            f"expected one optimizer, or one per store entry {entries} (the layout before the "
            "shared Adam); was it written by another configuration?")
    groups, state, n = [], {}, 0
    for s in states:
        for g in s["param_groups"]:
            ids = list(range(n, n + len(g["params"])))
            state.update({new: s["state"][old] for new, old in zip(ids, g["params"])
                          if old in s["state"]})  # a parameter never stepped has no state
            groups.append({**g, "params": ids, **flags})
            n += len(ids)
    checkpoint["optimizer_states"] = [{"state": state, "param_groups": groups}]
    scheds = checkpoint.get("lr_schedulers") or []
    if len(scheds) == 1 and len(scheds[0].get("base_lrs", [])) == 1:
        means = entries.index("means")
        sched = dict(scheds[0])
        sched["base_lrs"] = [sched["base_lrs"][0] if i == means else g["lr"]
                             for i, g in enumerate(groups)]
        if "_last_lr" in sched:
            sched["_last_lr"] = [sched["_last_lr"][0] if i == means else g["lr"]
                                 for i, g in enumerate(groups)]
        sched["lr_lambdas"] = [None] * len(groups)
        checkpoint["lr_schedulers"] = [sched]
