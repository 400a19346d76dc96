"""Densification keeps every per-Gaussian tensor and its Adam moments row-aligned."""

import math

import torch

from psplat.bases import Gaussian3D, GaussianStore
from psplat.bases.densify import Densifier


def _store_with_tag(n: int):
    g = torch.Generator().manual_seed(0)
    base = Gaussian3D()
    points = torch.rand(n, 3, generator=g)
    colors = torch.rand(n, 3, generator=g)
    store = GaussianStore()
    for k, init in base.init_params(points, colors, scene_scale=1.0).items():
        store.add(k, init.value, init.lr)
    # An extra per-Gaussian tensor, as a head would add: each row remembers its Gaussian.
    store.add("tag", torch.arange(n, dtype=torch.float32)[:, None].repeat(1, 4), lr=1e-3)
    return store


def test_densify_and_prune_keep_extra_tensor_and_moments_aligned():
    n = 12
    store = _store_with_tag(n)
    p = store.params
    with torch.no_grad():
        # Gaussians 0-3 small (-> duplicated), 4-7 large (-> split), 8-9 transparent (-> pruned).
        p["scales"][:4] = math.log(0.001)
        p["scales"][4:8] = math.log(0.5)
        p["scales"][8:] = math.log(0.001)
        p["opacities"][8:10] = -10.0
    before = {k: v.detach().clone() for k, v in p.items()}
    opts = store.make_optimizers()
    # Plant Adam moments that encode the row index, to check they move with their rows.
    for k, opt in opts.items():
        param = p[k]
        tag = before["tag"][:, :1].reshape(-1, *([1] * (param.dim() - 1))).expand_as(param)
        opt.state[param] = {"step": torch.tensor(1.0), "exp_avg": tag.clone(), "exp_avg_sq": tag.clone() + 100}

    dens = Densifier(enabled=True, refine_start_iter=0, refine_every=1, grow_grad2d=1e-3,
                     grow_scale3d=0.01, reset_every=10**9, prune_opa=0.005)
    dens.initialize(scene_scale=1.0)
    ids = torch.arange(n)
    means2d = torch.zeros(n, 2, requires_grad=True)
    grad = torch.zeros(n, 2)
    grad[:8] = 1.0  # high view-space gradient for 0-7 only
    means2d.grad = grad
    info = Densifier.info(means2d, torch.full((n, 2), 5, dtype=torch.int32), ids, 100, 100)
    dens.post_backward(p, opts, step=1, info=info)

    store.check_aligned()
    tags = p["tag"][:, 0].detach().round().long()
    # 12 - 4 split parents + 4 duplicates + 8 split children - 2 pruned = 18
    assert p["means"].shape[0] == 18
    assert sorted(tags.tolist()) == sorted([0, 1, 2, 3] * 2 + [4, 5, 6, 7] * 2 + [10, 11])
    for r, t in enumerate(tags.tolist()):
        assert torch.equal(p["tag"][r], before["tag"][t])
        assert torch.equal(p["colors"][r], before["colors"][t])
        if t < 4 or t >= 10:  # duplicated or untouched: same geometry
            assert torch.equal(p["means"][r], before["means"][t])
        else:  # split: children shrink by 1.6
            assert torch.allclose(p["scales"][r], before["scales"][t] - math.log(1.6))
    # Moments: the first occurrence of an untouched/duplicated Gaussian keeps its planted moment,
    # new rows start at zero.
    for k, opt in opts.items():
        param = p[k]
        st = opt.state[param]
        assert st["exp_avg"].shape == param.shape
        m = st["exp_avg"].reshape(param.shape[0], -1)[:, 0]
        seen = set()
        for r, t in enumerate(tags.tolist()):
            if t in (0, 1, 2, 3, 10, 11) and t not in seen:
                assert m[r] == t, (k, r, t, m[r])
                seen.add(t)
            elif t in seen or 4 <= t < 8:
                assert m[r] == 0, (k, r, t)


def test_growth_never_overshoots_the_cap():
    n = 40
    store = _store_with_tag(n)
    opts = store.make_optimizers()
    dens = Densifier(enabled=True, max_gaussians=50, refine_start_iter=0, refine_every=1,
                     grow_grad2d=1e-3, reset_every=10**9, prune_opa=0.0)
    dens.initialize(scene_scale=1.0)
    means2d = torch.zeros(n, 2, requires_grad=True)
    means2d.grad = torch.rand(n, 2) + 1.0  # every Gaussian is a candidate
    info = Densifier.info(means2d, torch.full((n, 2), 5, dtype=torch.int32), torch.arange(n), 100, 100)
    dens.post_backward(store.params, opts, step=1, info=info)
    assert store.num_gaussians == 50
    store.check_aligned()
