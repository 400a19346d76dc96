"""InstanceQueries.mahalanobis_sq / attention (the quadratic-form matmul) against the
[M, Q, 3] difference formula they replaced: values and gradients in float64."""

import math

import torch

from psplat.core.rotations import quat_to_rotmat
from psplat.heads.instance import InstanceQueries


def _difference_form(q: InstanceQueries, p: torch.Tensor) -> torch.Tensor:
    """The former implementation, kept here as the reference."""
    rot = quat_to_rotmat(q.quats)
    d = p[:, None, :] - q.means[None]
    local = torch.einsum("mqi,qij->mqj", d, rot) / torch.exp(q.log_scales)[None]
    return local.square().sum(-1)


def _queries(num: int = 7, dim: int = 5, seed: int = 0) -> tuple[InstanceQueries, torch.Tensor,
                                                                 torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    q = InstanceQueries(num, dim).double()
    with torch.no_grad():
        # a room several metres from the origin, queries of very different sizes
        q.means.copy_(torch.tensor([4.0, -2.0, 7.0], dtype=torch.float64)
                      + 3 * torch.rand(num, 3, generator=g, dtype=torch.float64))
        q.log_scales.copy_(torch.empty(num, 3, dtype=torch.float64).uniform_(
            math.log(0.05), math.log(1.5), generator=g))
        q.quats.copy_(torch.randn(num, 4, generator=g, dtype=torch.float64))
        q.features.copy_(torch.randn(num, dim, generator=g, dtype=torch.float64))
    p = q.means.detach()[torch.randint(num, (40,), generator=g)] \
        + 0.5 * torch.randn(40, 3, generator=g, dtype=torch.float64)
    p[:num] = q.means.detach()  # points at the centres: m^2 = 0 exactly in the reference
    f = torch.randn(40, dim, generator=g, dtype=torch.float64)
    return q, p, f


def test_mahalanobis_matches_difference_form_float64():
    q, p, _ = _queries()
    ref = _difference_form(q, p)
    got = q.mahalanobis_sq(p)
    assert got.shape == ref.shape == (40, 7)
    torch.testing.assert_close(got, ref, rtol=1e-10, atol=1e-10)
    assert ref.max() > 100  # far points included, not only near ones


def test_gradients_match_difference_form_float64():
    q, p, f = _queries(seed=1)
    p.requires_grad_(True)
    f.requires_grad_(True)
    w = torch.randn(40, 7, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    leaves = [p, f, q.means, q.log_scales, q.quats, q.features]

    def grads(attn):
        return torch.autograd.grad((attn * w).sum(), leaves)

    got = grads(q.attention(p, f))
    ref = grads(torch.sigmoid(f @ q.features.T) * torch.exp(-0.5 * _difference_form(q, p)))
    for g_got, g_ref in zip(got, ref):
        torch.testing.assert_close(g_got, g_ref, rtol=1e-9, atol=1e-10)


def test_float32_close_to_float64_reference():
    """The default dtype: the expansion's rounding stays at float noise in the attention."""
    q, p, f = _queries(seed=2)
    ref = torch.sigmoid(f @ q.features.T) * torch.exp(-0.5 * _difference_form(q, p))
    q32 = q.float()
    got = q32.attention(p.float(), f.float())
    torch.testing.assert_close(got.double(), ref, rtol=0, atol=2e-5)
    assert (got >= 0).all() and (got <= 1).all()
