import pytest
import torch

from psplat.losses.instance import co_owner_groups, dice_loss, instance_losses, pseudo_instance_masks
from psplat.losses.matching import bce_cost, dice_cost, hungarian_match


def _random_masks(g, n, p):
    # disjoint random segments: each pixel belongs to one of n masks
    owner = torch.randint(n, (p,), generator=g)
    return (owner[None] == torch.arange(n)[:, None]).float()


def test_recovers_planted_permutation():
    g = torch.Generator().manual_seed(0)
    gt = _random_masks(g, 6, 400)
    perm = torch.randperm(10, generator=g)[:6]  # gt mask k lives in query perm[k]
    pred = torch.full((10, 400), 0.02)
    pred[perm] = 0.9 * gt + 0.05 + 0.03 * torch.rand(6, 400, generator=g)
    t_idx, q_idx = hungarian_match(pred, gt)
    found = dict(zip(t_idx.tolist(), q_idx.tolist()))
    assert found == {k: int(perm[k]) for k in range(6)}


def test_more_targets_than_queries_matches_what_fits():
    g = torch.Generator().manual_seed(1)
    gt = _random_masks(g, 8, 300)
    pred = gt[:5] * 0.8 + 0.1  # queries 0-4 equal targets 0-4
    with pytest.warns(UserWarning, match="only 5 queries"):
        t_idx, q_idx = hungarian_match(pred, gt)
    assert len(t_idx) == 5 and len(set(q_idx.tolist())) == 5
    assert dict(zip(t_idx.tolist(), q_idx.tolist())) == {k: k for k in range(5)}


def test_costs_hand_worked():
    pred = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    tgt = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    # dice = (2*1 + 1) / (1 + 2 + 1) = 3/4 -> cost 1/4
    assert torch.allclose(dice_cost(pred, tgt), torch.tensor([[0.25]]))
    p = torch.tensor([[0.5, 0.5]])
    t = torch.tensor([[1.0, 0.0]])
    assert torch.allclose(bce_cost(p, t), torch.tensor([[0.6931472]]), atol=1e-6)
    assert torch.allclose(dice_loss(tgt, tgt), torch.tensor(0.0))


def test_instance_loss_ignores_stuff_and_uses_matched_queries():
    sem = torch.tensor([[1, 1, 5, 5], [1, 6, 6, 6]])  # class 1 stuff, 5 and 6 things
    ins = torch.tensor([[0, 0, 7, 7], [0, 3, 3, 3]])
    masks, pix = pseudo_instance_masks(sem, ins, torch.tensor([5, 6]))
    assert pix.sum() == 5 and masks.shape == (2, 5)
    q = 4
    probs = torch.full((2, 4, q), 0.01)
    probs[0, 2:, 2] = 0.97  # instance 7 -> query 2
    probs[1, 1:, 0] = 0.97  # instance 3 -> query 0
    probs[:, :2, 3] = 0.97  # stuff pixels: whatever, must not matter
    terms = instance_losses(probs, sem, ins, torch.tensor([5, 6]))
    assert terms["ins_dice"] < 0.05 and terms["ins_bce"] < 0.05
    shuffled = probs[..., [1, 0, 3, 2]]  # a consistent relabelling of the queries: same loss
    terms2 = instance_losses(shuffled, sem, ins, torch.tensor([5, 6]))
    assert torch.allclose(terms["ins_dice"], terms2["ins_dice"])


def test_match_rejection_drops_pairs_above_the_dice_cost():
    # Two targets; query 0 overlaps target 0 well, query 1 touches target 1 on 1 of 60 pixels.
    tgt = torch.zeros(2, 120)
    tgt[0, :60] = 1
    tgt[1, 60:] = 1
    pred = torch.full((2, 120), 1e-3)
    pred[0, :60] = 0.9
    pred[1, 59:61] = 0.9  # one pixel of target 1 (and one of target 0)
    d = dice_cost(pred, tgt)
    assert d[0, 0] < 0.2 and d[1, 1] > 0.9  # the planted costs
    t_all, q_all = hungarian_match(pred, tgt)
    assert sorted(zip(t_all.tolist(), q_all.tolist())) == [(0, 0), (1, 1)]  # off: both kept
    t_idx, q_idx = hungarian_match(pred, tgt, max_dice_cost=0.9)
    assert list(zip(t_idx.tolist(), q_idx.tolist())) == [(0, 0)]
    # A threshold above the bad pair's cost keeps it again (the rule looks at that cost only).
    t_hi, _ = hungarian_match(pred, tgt, max_dice_cost=float(d[1, 1]) + 1e-4)
    assert t_hi.tolist() == [0, 1]


def test_instance_loss_all_matches_rejected_is_zero_with_a_graph():
    sem = torch.tensor([[5, 5, 5, 5]])
    ins = torch.tensor([[1, 1, 2, 2]])
    probs = torch.full((1, 4, 3), 1 / 3, requires_grad=True)
    off = instance_losses(probs, sem, ins, torch.tensor([5]))
    assert off["ins_dice"] > 0.3  # uniform maps are poor matches, kept when the rule is off
    terms = instance_losses(probs, sem, ins, torch.tensor([5]), max_dice_cost=0.1)
    assert float(terms["ins_dice"]) == 0.0 and float(terms["ins_bce"]) == 0.0
    (terms["ins_dice"] + terms["ins_bce"]).backward()
    assert probs.grad is not None and torch.all(probs.grad == 0)


def _merged_frame():
    """One merged pseudo segment over 8 thing pixels; query 0 holds its left half, query 1 its right
    half, query 2 sits on both the segment and a second segment (pixels 8-11)."""
    sem = torch.full((1, 12), 5)
    ins = torch.tensor([[1] * 8 + [2] * 4])
    probs = torch.full((1, 12, 3), 0.01)
    probs[0, :4, 0] = 0.98
    probs[0, 4:8, 1] = 0.98
    probs[0, 6:12, 2] = 0.5  # 2 of its 6 pixels inside segment 1: straddles both
    probs = probs / probs.sum(-1, keepdim=True)
    return probs, sem, ins


def test_co_owner_groups_take_unmatched_queries_inside_a_matched_mask():
    probs, sem, ins = _merged_frame()
    masks, pix = pseudo_instance_masks(sem, ins, torch.tensor([5]))
    pred = probs.reshape(-1, 3)[pix].T
    # Hand-worked: segment 1 (pixels 0-7) is matched to query 0 or 1, segment 2 to query 2.
    tgt_idx, q_idx = hungarian_match(pred, masks)
    pairs = dict(zip(tgt_idx.tolist(), q_idx.tolist()))
    assert pairs[1] == 2 and pairs[0] in (0, 1)
    groups = co_owner_groups(pred, masks, tgt_idx, q_idx, share=0.8)
    row = tgt_idx.tolist().index(0)
    assert groups[row].tolist() == [True, True, False]  # both halves, not the matched straddler
    assert groups[1 - row].tolist() == [False, False, True]
    # A query with less than `share` of its mass inside is left out; a matched one never joins twice.
    assert co_owner_groups(pred, masks, tgt_idx, q_idx, share=1.0)[row].sum() == 1


def test_co_owner_loss_makes_a_merged_mask_neutral_about_the_split():
    probs, sem, ins = _merged_frame()
    probs = probs.clone().requires_grad_(True)
    thing = torch.tensor([5])
    off = instance_losses(probs, sem, ins, thing)
    on = instance_losses(probs, sem, ins, thing, co_owner_share=0.8)
    assert on["ins_dice"] < off["ins_dice"] - 0.1  # the two halves together cover the segment (mean of 2 masks)
    # The loss sees the two halves only through their sum: both queries get the same gradient on
    # every pixel of the merged segment (neutral about the split). Off, only the matched query is
    # scored, and it is pulled onto the other half far harder than anything on.
    g_off = torch.autograd.grad(off["ins_dice"] + off["ins_bce"], probs)[0]
    g_on = torch.autograd.grad(on["ins_dice"] + on["ins_bce"], probs)[0]
    assert torch.equal(g_on[0, :8, 0], g_on[0, :8, 1])
    assert not torch.allclose(g_off[0, :8, 0], g_off[0, :8, 1])
    assert g_off[0, :8, :2].abs().max() > 10 * g_on[0, :8, :2].abs().max()
