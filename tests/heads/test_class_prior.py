"""head.class_prior_power: the prior-adjusted argmax of the semantic head (psplat/heads/class_prior.py)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from psplat.data.frames import FrameStack
from psplat.heads.class_prior import DEFAULT_PRIOR_POWER, log_class_prior, pseudo_class_counts
from psplat.heads.semantic import SemanticHead


def _scene(stack_kind: str):
    rng = np.random.default_rng(3)
    masks = rng.integers(0, 4, size=(5, 6, 7)).astype(np.uint8)  # classes 0 (void) .. 3
    stack = FrameStack(masks, torch.int64) if stack_kind == "frames" else torch.from_numpy(masks.astype(np.int64))
    return SimpleNamespace(pseudo_semantic=stack, train_ids=[0, 2, 3]), masks


@pytest.mark.parametrize("stack_kind", ["frames", "tensor"])
def test_counts_are_the_training_frames_labelled_pixels(stack_kind):
    scene, masks = _scene(stack_kind)
    counts = pseudo_class_counts(scene, num_classes=5)  # class 4 never appears
    train = masks[[0, 2, 3]]
    expected = [int((train == c).sum()) for c in range(1, 5)]  # void and the test frames left out
    assert counts.tolist() == expected
    assert counts[-1] == 0


def test_log_prior_hand_worked():
    lp = log_class_prior(torch.tensor([3.0, 1.0, 0.0]))  # +1 each: 4, 2, 1 of 7
    assert torch.allclose(lp, torch.log(torch.tensor([4 / 7, 2 / 7, 1 / 7])), atol=1e-6)


def _head(power, prior):
    return SemanticHead(num_classes=3, blend="label", prior_power=power,
                        log_prior=torch.log(torch.tensor(prior)))


def test_adjusted_argmax_hand_worked():
    # p = (0.55, 0.45), prior = (0.9, 0.1): plain argmax -> class 1; with power 0.1,
    # log 0.55 - 0.1 log 0.9 = -0.587 < log 0.45 - 0.1 log 0.1 = -0.568 -> class 2 (the rare one).
    logp = torch.log(torch.tensor([[[0.55, 0.45]]]))
    assert _head(0.0, [0.9, 0.1]).predicted_class(logp).item() == 1
    assert _head(0.1, [0.9, 0.1]).predicted_class(logp).item() == 2
    # A clear majority is kept: p = (0.7, 0.3) needs power > log(0.7/0.3) / log 9 = 0.386.
    logp = torch.log(torch.tensor([[[0.7, 0.3]]]))
    assert _head(0.35, [0.9, 0.1]).predicted_class(logp).item() == 1
    assert _head(0.4, [0.9, 0.1]).predicted_class(logp).item() == 2


def test_renders_and_gaussian_labels_agree_and_the_loss_is_unchanged():
    """One Gaussian's distribution blended alone: its rendered class and its PLY class are the
    same adjusted argmax, and the training loss does not see the prior."""
    head = _head(0.1, [0.9, 0.1])
    plain = _head(0.0, [0.9, 0.1])
    plain.load_state_dict(head.state_dict())
    # A feature whose decoded distribution is near (0.55, 0.45): set the last layer by hand.
    with torch.no_grad():
        for m in (head, plain):
            m.decoder[2].weight.zero_()
            m.decoder[2].bias.copy_(torch.log(torch.tensor([0.55, 0.45])))
    feat = torch.randn(1, head.feature_dim)
    params = {"sem_feat": feat}
    dist = head.gaussian_channels(params, None, torch.tensor([0]))  # [1, 2]
    blended = (0.8 * dist).reshape(1, 1, 2)  # alpha 0.8 at one pixel
    maps, maps0 = head.decode(blended), plain.decode(blended)
    assert maps["semantic"].item() == 2 and maps0["semantic"].item() == 1
    assert head.gaussian_labels(params, None)["semantic_class"].item() == 2
    assert plain.gaussian_labels(params, None)["semantic_class"].item() == 1
    view = {"pseudo_semantic": torch.tensor([[1]])}
    assert torch.equal(head.losses(maps, view)["sem"], plain.losses(maps0, view)["sem"])
    assert math.isclose(head.losses(maps, view)["sem"].item(), -math.log(0.55), rel_tol=1e-5)


def test_bad_power_or_missing_prior_is_an_error():
    with pytest.raises(ValueError, match="class_prior_power"):
        _head(-0.1, [0.5, 0.5])
    with pytest.raises(ValueError, match="prior"):
        SemanticHead(num_classes=3, prior_power=0.1)
    with pytest.raises(ValueError, match="2 entries"):
        SemanticHead(num_classes=3, prior_power=0.1, log_prior=torch.zeros(3))


def test_conf_default_is_the_code_default():
    """Old run folders (no key) are predicted with DEFAULT_PRIOR_POWER: it must be the conf's."""
    conf = OmegaConf.load("conf/head/panoptic.yaml")
    assert conf.class_prior_power == DEFAULT_PRIOR_POWER
