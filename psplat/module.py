"""The LightningModule: one training step = project, blend every head's channels, losses, step.

Data flow of a step (see ../shared/design.md):
    base.activate -> rasterizer.project -> heads' channels (visible Gaussians only)
    -> one rasterizer.render of [rgb | head channels] -> losses -> backward -> Adam -> densify
"""

from __future__ import annotations

import math
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from psplat.bases.base import GaussianBase
from psplat.bases.densify import Densifier
from psplat.bases.store import GaussianStore
from psplat.cameras import Camera
from psplat.heads.base import Head
from psplat.losses.photometric import psnr, rgb_loss


class PanopticSplatting(L.LightningModule):
    def __init__(self, base: GaussianBase, rasterizer, heads: dict[str, Head] | None = None,
                 loss_weights: dict[str, float] | None = None, ssim_lambda: float = 0.2,
                 densifier: Densifier | None = None, max_steps: int = 1000,
                 means_lr_final_ratio: float = 0.01, background: tuple[float, float, float] = (0, 0, 0),
                 log_images_every: int = 0):
        super().__init__()
        # Manual optimisation: one Adam per store entry (gsplat's layout), stepped by hand so
        # the densifier can edit tensors and moments between steps.
        self.automatic_optimization = False
        self.base = base
        self.rasterizer = rasterizer
        self.heads = nn.ModuleDict(heads or {})
        self.store = GaussianStore()
        self.loss_weights = dict(loss_weights or {})
        self.ssim_lambda = ssim_lambda
        self.densifier = densifier
        self.max_steps = max_steps
        self.means_lr_final_ratio = means_lr_final_ratio
        self.register_buffer("background", torch.tensor(background, dtype=torch.float32))
        self.scene_scale = 1.0
        self._store_optimizers: dict[str, torch.optim.Optimizer] = {}
        self.log_images_every = log_images_every

    # ------------------------------------------------------------------ setup
    def init_gaussians(self, points: Tensor, colors: Tensor, scene_scale: float) -> None:
        """points [P, 3], colors [P, 3]: the back-projected RGB-D cloud of the training frames."""
        self.scene_scale = float(scene_scale)
        for name, init in self.base.init_params(points, colors, scene_scale).items():
            self.store.add(name, init.value, init.lr)
        for head in self.heads.values():
            for name, init in head.init_params(points).items():
                self.store.add(name, init.value, init.lr)
        if self.densifier is not None:
            self.densifier.initialize(scene_scale)

    @property
    def params(self):
        return self.store.params

    def configure_optimizers(self):
        self._store_optimizers = self.store.make_optimizers()
        opts = list(self._store_optimizers.values())
        head_params = [p for h in self.heads.values() for p in h.parameters()]
        if head_params:
            opts.append(torch.optim.Adam([{"params": [p for p in h.parameters()], "lr": h.lr}
                                          for h in self.heads.values() if list(h.parameters())]))
        return opts

    # ------------------------------------------------------------------ rendering
    @staticmethod
    def camera_of(view: dict) -> Camera:
        h, w = view["image"].shape[:2]
        return Camera.from_c2w(view["c2w"], view["K"], w, h)

    def render(self, view: dict) -> dict[str, Any]:
        """Render every channel group of one view in one compositing pass.

        Returns maps: rgb [H,W,3], depth [H,W], alpha [H,W], each head's decoded maps, and
        `projection` (for densification).
        """
        geom = self.base.activate(self.params)
        cam = self.camera_of(view)
        proj = self.rasterizer.project(geom.means, geom.quats, geom.scales, geom.opacities, cam)
        groups = [("rgb", geom.colors[proj.ids])]
        for key, head in self.heads.items():
            groups.append((key, head.gaussian_channels(self.params, geom, proj.ids)))
        channels = torch.cat([g for _, g in groups], dim=-1)
        # Only the RGB channels see the background colour.
        bg = torch.zeros(channels.shape[-1], device=channels.device, dtype=channels.dtype)
        bg[:3] = self.background
        out = self.rasterizer.render(proj, channels, background=bg)
        maps: dict[str, Any] = {"depth": out.depth, "alpha": out.alpha, "projection": proj}
        start = 0
        for key, g in groups:
            blended = out.channels[..., start:start + g.shape[-1]]
            start += g.shape[-1]
            if key == "rgb":
                maps["rgb"] = blended
            else:
                maps.update(self.heads[key].decode(blended))
        return maps

    # ------------------------------------------------------------------ training
    def compute_losses(self, maps: dict, view: dict) -> tuple[Tensor, dict[str, Tensor]]:
        """Unweighted terms from each part, weighted in one place from conf/loss."""
        terms = rgb_loss(maps["rgb"], view["image"], self.ssim_lambda)
        terms = {"rgb": terms["rgb"], "l1": terms["l1"].detach(), "dssim": terms["dssim"].detach()}
        for head in self.heads.values():
            terms.update(head.losses(maps, view))
        terms.update(self.base.geometry_losses(maps, view))
        active = [k for k, v in terms.items() if v.requires_grad]
        missing = [k for k in active if k not in self.loss_weights]
        if missing:
            raise KeyError(f"loss terms {missing} have no weight in conf/loss (loss.weights.<term>)")
        total = sum(self.loss_weights[k] * terms[k] for k in active)
        return total, terms

    def _decay_means_lr(self) -> None:
        opt = self._store_optimizers.get("means")
        if opt is None:
            return
        t = min(self.global_step / max(self.max_steps, 1), 1.0)
        lr0 = self.store.lrs["means"]
        opt.param_groups[0]["lr"] = lr0 * math.exp(t * math.log(self.means_lr_final_ratio))

    def training_step(self, view: dict, batch_idx: int):
        step = self.global_step
        maps = self.render(view)
        total, terms = self.compute_losses(maps, view)
        proj = maps["projection"]
        info = None
        if self.densifier is not None:
            info = Densifier.info(proj.means2d, proj.radii, proj.ids, proj.camera.width,
                                  proj.camera.height)
            self.densifier.pre_backward(self.params, self._store_optimizers, step, info)
        opts = self.optimizers()
        opts = opts if isinstance(opts, list) else [opts]
        self.manual_backward(total)
        self._decay_means_lr()
        # Lightning counts a global step per LightningOptimizer.step(): step the first through
        # Lightning and the rest raw, so one training step is one global step.
        opts[0].step()
        for opt in opts[1:]:
            opt.optimizer.step()
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        if self.densifier is not None:
            self.densifier.post_backward(self.params, self._store_optimizers, step, info)
            self.store.check_aligned()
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
        if batch_idx == 0 and self.logger is not None:
            from psplat.viz import log_panel, view_panel

            log_panel(self.logger, "val/panel", view_panel(maps, view), self.global_step)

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
        extra = checkpoint.get("psplat", {})
        self.scene_scale = extra.get("scene_scale", self.scene_scale)
        if self.densifier is not None and extra.get("densifier_state") is not None:
            self.densifier.state = extra["densifier_state"]
