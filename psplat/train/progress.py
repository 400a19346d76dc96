"""A run log a user can read: a progress bar in steps of trainer.max_steps, and no advice that is
not theirs to act on.

psplat trains with one view per step and epochs of (number of training frames) steps, so
Lightning's own bar reads `Epoch 124/-2` (max_epochs is unset); `StepProgressBar` shows
`steps 1234/3000` instead.  `quiet_third_party` drops Lightning's small-run advice (logging
interval vs batches per epoch, dataloader workers, manual-optimisation checkpoints), its
start-up banners (GPU/TPU available, LitLogger tip) and library deprecation notices; psplat's
own warnings (logger "psplat", warnings raised from psplat code) are untouched.
"""

from __future__ import annotations

import logging
import warnings

from lightning.pytorch.callbacks import TQDMProgressBar
from lightning.pytorch.callbacks.progress.tqdm_progress import _update_n

# Lightning UserWarnings that describe Lightning's defaults, not a problem with the user's run
# (matched on Lightning's own wording: rank_zero_warn attributes them to the caller's module).
_ADVICE = (
    r"Using ModelCheckpoint with manual optimization", r".*log_every_n_steps", r".*smaller than the logging interval",
    r".*does not have many workers", r"Checkpoint directory .* exists and is not empty",
    r".*isinstance\(treespec, LeafSpec\)", r".*It is recommended to use `self.log\(.*sync_dist=True",
)


def quiet_third_party() -> None:
    for pattern in _ADVICE:
        warnings.filterwarnings("ignore", message=pattern)
    for category in (DeprecationWarning, FutureWarning):
        for module in (r"lightning.*", r"torch.*", r"torchmetrics.*", r"lightning_utilities.*"):
            warnings.filterwarnings("ignore", category=category, module=module)
    # "GPU available: False", "TPU available", "💡 Tip: ... LitLogger": INFO of these loggers.
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.pytorch.accelerators.cuda",
                 "lightning.fabric.utilities.seed"):
        logging.getLogger(name).setLevel(logging.WARNING)


class StepProgressBar(TQDMProgressBar):
    """One bar over the whole run: global step of max_steps, across Lightning's epochs."""

    @property
    def train_description(self) -> str:
        return "steps"

    def on_train_epoch_start(self, trainer, *_) -> None:
        bar = self.train_progress_bar
        if bar.total != trainer.max_steps:  # first epoch (or a resumed run): size it once
            bar.reset(total=trainer.max_steps)
            bar.initial = 0
            _update_n(bar, trainer.global_step)
        bar.set_description("steps")

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if self._should_update(step, trainer.max_steps):
            _update_n(self.train_progress_bar, step)
            self.train_progress_bar.set_postfix(self.get_metrics(trainer, pl_module))

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        if not self.train_progress_bar.disable:
            self.train_progress_bar.set_postfix(self.get_metrics(trainer, pl_module))


def progress_callbacks(progress_bar: bool) -> list:
    """[StepProgressBar()] when the bar is on (Lightning refuses a bar callback when it is off)."""
    return [StepProgressBar()] if progress_bar else []
