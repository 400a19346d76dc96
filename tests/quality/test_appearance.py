"""Per-image exposure compensation: identity at start, recovers a planted affine colour, only
its own image, and never reaches rendering (off at test time)."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from psplat.model.appearance import ExposureCompensation, build_appearance


def test_identity_at_start_and_index_checked():
    comp = ExposureCompensation(4)
    rgb = torch.rand(5, 6, 3)
    torch.testing.assert_close(comp(rgb, 2), rgb)
    assert float(comp.regularizer().detach()) == 0.0
    with pytest.raises(IndexError, match="image index 4"):
        comp(rgb, 4)


def test_recovers_planted_affine_colours_up_to_their_common_part():
    g = torch.Generator().manual_seed(0)
    # Three training images with planted (A_i - I, b_i) of zero mean, and a held-out image 3.
    dA = torch.tensor([[[0.3, 0.05, 0.0], [0.0, 0.1, -0.04], [0.02, 0.0, -0.2]],
                       [[-0.1, 0.0, 0.02], [0.03, -0.15, 0.0], [0.0, 0.01, 0.1]]])
    dA = torch.cat([dA, -dA.sum(0, keepdim=True)])
    db = torch.tensor([[0.03, -0.02, 0.05], [-0.01, 0.04, 0.0]])
    db = torch.cat([db, -db.sum(0, keepdim=True)])
    rgb = torch.rand(16, 16, 3, generator=g)
    targets = [rgb @ (torch.eye(3) + dA[i]).T + db[i] for i in range(3)]
    comp = ExposureCompensation(4, reg=0.0, train_ids=[0, 1, 2])
    opt = torch.optim.Adam(comp.parameters(), lr=0.02)
    for step in range(900):
        i = step % 3
        loss = (comp(rgb, i) - targets[i]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    for i in range(3):
        A, b = comp.transform(i)
        torch.testing.assert_close(A, torch.eye(3) + dA[i], atol=3e-3, rtol=0)
        torch.testing.assert_close(b, db[i], atol=3e-3, rtol=0)
    assert not comp.delta[3].any()  # the held-out image's own parameters never move


def test_centring_removes_a_common_exposure_change():
    # Every training image brighter by the same gain: the centred transforms stay the identity
    # (the change belongs in the scene's colours), whatever the raw parameters hold.
    comp = ExposureCompensation(3, train_ids=[0, 1, 2])
    with torch.no_grad():
        comp.delta[:, 0, 0] = comp.delta[:, 1, 1] = comp.delta[:, 2, 2] = 0.3
        comp.delta[:, :, 3] = 0.1
    rgb = torch.rand(4, 4, 3)
    for i in range(3):
        torch.testing.assert_close(comp(rgb, i), rgb)


def test_build_from_config():
    assert build_appearance(OmegaConf.create({"kind": "none"}), 5) is None
    comp = build_appearance(OmegaConf.create({"kind": "affine", "lr": 0.1, "reg": 0.5}), 5)
    assert comp.delta.shape == (5, 3, 4) and comp.lr == 0.1 and comp.reg == 0.5
    with pytest.raises(ValueError, match="appearance.kind"):
        build_appearance(OmegaConf.create({"kind": "bilateral"}), 5)


def test_closed_form_gain_recovers_planted_gains_up_to_their_geometric_mean():
    from psplat.model.appearance import ExposureGain

    g = torch.Generator().manual_seed(3)
    rgb = torch.rand(8, 8, 3, generator=g) * 0.8
    gains = torch.tensor([[1.3, 1.2, 1.1], [0.7, 0.8, 0.9], [1.0, 1.5, 0.6]])
    comp = ExposureGain(4, momentum=0.5, train_ids=[0, 1, 2]).train()
    torch.testing.assert_close(comp(rgb, 0), rgb * comp.gain(0))  # first visit: its own estimate
    for i in (1, 2, 0, 1, 2):
        comp(rgb, i, rgb * gains[i])
    comp(rgb, 0, rgb * gains[0])
    centred = gains / gains.log().mean(0).exp()
    for i in range(3):
        torch.testing.assert_close(comp.gain(i), centred[i], atol=1e-5, rtol=0)
    torch.testing.assert_close(comp.gain(3), torch.ones(3))  # held-out image: never seen, gain 1
    comp.eval()
    before = comp.gain(1).clone()
    comp(rgb, 1, rgb * 5.0)  # eval mode: no update
    torch.testing.assert_close(comp.gain(1), before)
    assert build_appearance(OmegaConf.create({"kind": "gain", "momentum": 0.5}), 4).momentum == 0.5
