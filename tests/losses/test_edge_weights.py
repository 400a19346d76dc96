"""loss.edge_weight: boundary distances against brute force, and the weighted losses against
hand-written weighted sums."""

import itertools

import pytest
import torch
import torch.nn.functional as F

from psplat.heads.semantic import SemanticHead
from psplat.losses.edge_weights import boundary_distance, edge_weights, label_boundary
from psplat.losses.instance import dice_loss, instance_losses


def brute_boundary_distance(labels: torch.Tensor, cap: int) -> torch.Tensor:
    """Chessboard distance to the nearest pixel that has a 4-neighbour with another label."""
    h, w = labels.shape
    edge = [(y, x) for y, x in itertools.product(range(h), range(w))
            if any(0 <= y + dy < h and 0 <= x + dx < w and labels[y + dy, x + dx] != labels[y, x]
                   for dy, dx in ((0, 1), (1, 0), (0, -1), (-1, 0)))]
    out = torch.full((h, w), float(cap))
    for y, x in itertools.product(range(h), range(w)):
        for ey, ex in edge:
            out[y, x] = min(out[y, x], max(abs(y - ey), abs(x - ex)))
    return out.clamp(max=cap)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_boundary_distance_matches_brute_force(seed):
    g = torch.Generator().manual_seed(seed)
    # blocky random labels (4 classes on a coarse grid, upsampled) so that there are interiors
    labels = torch.randint(0, 4, (4, 5), generator=g).repeat_interleave(5, 0).repeat_interleave(4, 1)
    labels[7, 3] = 9  # a one-pixel segment
    for cap in (1, 3, 6):
        assert torch.equal(boundary_distance(labels, cap), brute_boundary_distance(labels, cap))


def test_edge_weights_ramp_hand_worked():
    labels = torch.zeros(3, 9, dtype=torch.long)
    labels[:, 5:] = 1  # boundary between columns 4 and 5
    w = edge_weights(labels, 3, 0.25)[0]
    expected = torch.tensor([1, 1, 0.75, 0.5, 0.25, 0.25, 0.5, 0.75, 1.0])
    assert torch.allclose(w, expected)
    assert not label_boundary(torch.zeros(4, 4, dtype=torch.long)).any()
    assert torch.equal(edge_weights(torch.zeros(4, 4, dtype=torch.long), 2, 0.1), torch.ones(4, 4))


def test_edge_weights_reject_bad_keys():
    with pytest.raises(ValueError, match="radius_px"):
        edge_weights(torch.zeros(2, 2, dtype=torch.long), 0, 0.2)
    with pytest.raises(ValueError, match="min_weight"):
        edge_weights(torch.zeros(2, 2, dtype=torch.long), 2, 1.5)


def test_semantic_loss_is_the_weighted_mean_nll():
    torch.manual_seed(0)
    h, w, c = 6, 8, 4
    labels = torch.randint(0, c, (h, w))  # 0 = void among them
    labels[:, :3] = 2
    logp = F.log_softmax(torch.randn(h, w, c - 1), -1)
    head = SemanticHead(num_classes=c, edge_radius_px=2, edge_min_weight=0.3)
    got = head.losses({"semantic_logp": logp}, {"pseudo_semantic": labels})["sem"]
    wts = edge_weights(labels, 2, 0.3)
    num = den = 0.0
    for y, x in itertools.product(range(h), range(w)):
        if labels[y, x] > 0:
            num += wts[y, x] * -logp[y, x, labels[y, x] - 1]
            den += wts[y, x]
    assert torch.allclose(got, num / den)
    # weight 1 everywhere (min_weight 1) is the plain cross-entropy
    plain = SemanticHead(num_classes=c).losses({"semantic_logp": logp}, {"pseudo_semantic": labels})["sem"]
    ones = SemanticHead(num_classes=c, edge_radius_px=2, edge_min_weight=1.0)
    assert torch.allclose(ones.losses({"semantic_logp": logp}, {"pseudo_semantic": labels})["sem"], plain)


def test_weighted_dice_hand_worked():
    pred = torch.tensor([[0.5, 1.0, 0.0]])
    target = torch.tensor([[1.0, 1.0, 0.0]])
    weight = torch.tensor([2.0, 1.0, 3.0])
    # 2 Σwpt = 2 (1 + 1) = 4; Σwp = 1 + 1 = 2; Σwt = 2 + 1 = 3 -> 1 - (4 + 1) / (5 + 1)
    assert torch.allclose(dice_loss(pred, target, weight), torch.tensor(1 - 5 / 6))
    assert torch.allclose(dice_loss(pred, target, torch.ones(3)), dice_loss(pred, target))


def test_instance_losses_with_unit_weights_equal_the_plain_ones():
    torch.manual_seed(1)
    h, w, q = 8, 8, 3
    sem = torch.ones(h, w, dtype=torch.long)  # class 1 = a thing
    ins = torch.zeros(h, w, dtype=torch.long)
    ins[:, :4], ins[:, 4:] = 1, 2
    probs = torch.softmax(torch.randn(h, w, q), -1)
    things = torch.tensor([1])
    plain = instance_losses(probs, sem, ins, things)
    ones = instance_losses(probs, sem, ins, things, edge_radius_px=3, edge_min_weight=1.0)
    for k in plain:
        assert torch.allclose(plain[k], ones[k])
    # a real ramp changes the loss and keeps it finite
    ramp = instance_losses(probs, sem, ins, things, edge_radius_px=3, edge_min_weight=0.1)
    assert all(torch.isfinite(v) for v in ramp.values())
    assert not torch.allclose(ramp["ins_bce"], plain["ins_bce"])
