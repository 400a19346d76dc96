"""The class prior of the training pseudo masks, for the semantic head's prior-adjusted argmax.

Why: the semantic head's per-Gaussian class distribution is, at its optimum, the share of the
views that label the Gaussian each way.  Noisy 2D masks move every boundary a few pixels per
frame, so a thin or small object (a lamp pole, a box) is labelled itself in fewer than half the
views that see it and a plain argmax hands it to its larger neighbour.  Subtracting
`prior_power * log(prior)` from the log-probabilities before the argmax (the logit adjustment of
Menon et al., "Long-tail learning via logit adjustment", ICLR 2021: the Bayes rule for a
class-balanced error, which class-averaged PQ and mIoU are) gives those pixels back.  Measured
on the generator's room x noise ladder (docs/robustness.md, docs/results.md).

The prior is read off the training inputs only (the pseudo masks the model trains on, after
the depth check and the view vote), never the ground truth.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

#: head.class_prior_power's default (conf/head/panoptic.yaml says the same; a test checks): also
#: what a run folder saved before the key existed is predicted with.
DEFAULT_PRIOR_POWER = 0.1


def pseudo_class_counts(scene, num_classes: int) -> Tensor:
    """[num_classes - 1] float64: labelled pixels of each class id 1.. over the training frames'
    pseudo masks (void, id 0, not counted).  One frame at a time, so a long scan's stack is never
    widened to int64 at once."""
    stack = scene.pseudo_semantic
    raw = getattr(stack, "raw", None)  # FrameStack: the stored array; else an [F, H, W] tensor
    counts = np.zeros(num_classes, dtype=np.int64)
    for i in scene.train_ids:
        ids = np.asarray(raw[i] if raw is not None else stack[i].cpu().numpy()).ravel()
        counts += np.bincount(ids, minlength=num_classes)[:num_classes]
    return torch.from_numpy(counts[1:]).double()


def log_class_prior(counts: Tensor) -> Tensor:
    """[C-1] pixel counts -> [C-1] float32 log prior; one pseudo-count each, so a class that
    never appears in the masks gets a large (finite) boost rather than an infinite one."""
    counts = counts.double() + 1.0
    return torch.log(counts / counts.sum()).float()
