"""Per-image exposure compensation: identity at start, recovers a planted affine colour, only
its own image, and never reaches rendering (off at test time)."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from psplat.appearance import ExposureCompensation, build_appearance


def test_identity_at_start_and_index_checked():
    comp = ExposureCompensation(4)
    rgb = torch.rand(5, 6, 3)
    torch.testing.assert_close(comp(rgb, 2), rgb)
    assert float(comp.regularizer().detach()) == 0.0
    with pytest.raises(IndexError, match="image index 4"):
        comp(rgb, 4)


def test_recovers_a_planted_affine_colour_of_one_image_only():
    g = torch.Generator().manual_seed(0)
    A = torch.tensor([[1.3, 0.05, 0.0], [0.0, 1.1, -0.04], [0.02, 0.0, 0.8]])
    b = torch.tensor([0.03, -0.02, 0.05])
    rgb = torch.rand(16, 16, 3, generator=g)
    target = rgb @ A.T + b
    comp = ExposureCompensation(3, reg=0.0)
    opt = torch.optim.Adam(comp.parameters(), lr=0.02)
    for _ in range(800):
        loss = (comp(rgb, 1) - target).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    A1, b1 = comp.transform(1)
    torch.testing.assert_close(A1, A, atol=2e-3, rtol=0)
    torch.testing.assert_close(b1, b, atol=2e-3, rtol=0)
    for other in (0, 2):  # untouched images stay at the identity
        A0, b0 = comp.transform(other)
        torch.testing.assert_close(A0, torch.eye(3))
        assert not b0.any()


def test_build_from_config():
    assert build_appearance(OmegaConf.create({"kind": "none"}), 5) is None
    comp = build_appearance(OmegaConf.create({"kind": "affine", "lr": 0.1, "reg": 0.5}), 5)
    assert comp.delta.shape == (5, 3, 4) and comp.lr == 0.1 and comp.reg == 0.5
    with pytest.raises(ValueError, match="appearance.kind"):
        build_appearance(OmegaConf.create({"kind": "bilateral"}), 5)
