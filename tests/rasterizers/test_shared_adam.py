"""The shared Adam over the store (one parameter group per entry) against the per-entry Adams
it replaced: same parameters and moments after steps with densification (clone, split, prune,
opacity reset), the module's groups and schedule, and old-layout checkpoints resuming."""

import io
import math

import pytest
import torch

from psplat.bases.densify import Densifier
from psplat.bases.gs3d import Gaussian3D
from psplat.bases.store import GaussianStore
from psplat.model.module import PanopticSplatting, upgrade_optimizer_layout


def _store(n: int = 40, seed: int = 0) -> GaussianStore:
    g = torch.Generator().manual_seed(seed)
    base = Gaussian3D()
    store = GaussianStore()
    for k, init in base.init_params(torch.rand(n, 3, generator=g), torch.rand(n, 3, generator=g),
                                    scene_scale=1.0).items():
        store.add(k, init.value, init.lr)
    store.add("feat", torch.randn(n, 5, generator=g), lr=5e-3)
    with torch.no_grad():  # a mix that densification clones, splits and prunes
        store.params["scales"][: n // 4] = math.log(0.002)
        store.params["scales"][n // 4: n // 2] = math.log(0.4)
        store.params["opacities"][-4:] = -8.0
    return store


def _loss(params) -> torch.Tensor:
    """Row-count agnostic, non-linear in every entry (so moments differ per row)."""
    return sum((torch.sin(3 * p) * p).sum() + (p * p).mean() for p in params.values())


def _train(store: GaussianStore, shared: bool, steps: int = 9) -> tuple[dict, int]:
    """steps of Adam with densification every 3 steps (opacity reset at 6) -> views/opts."""
    torch.manual_seed(0)  # splits sample their children's positions
    if shared:
        opt, opts = store.make_optimizer()
        stepping = [opt]
    else:
        opts = store.make_optimizers()
        stepping = list(opts.values())
    dens = Densifier(enabled=True, refine_start_iter=0, refine_every=3, reset_every=6,
                     grow_grad2d=2e-4, grow_scale3d=0.01, prune_opa=0.005)
    dens.initialize(scene_scale=1.0)
    for step in range(steps):
        p = store.params
        n = store.num_gaussians
        means2d = (p["means"][:, :2] * 50).detach().requires_grad_(True)
        info = Densifier.info(means2d, torch.full((n, 2), 4, dtype=torch.int32),
                              torch.arange(n), 100, 100)
        dens.pre_backward(p, opts, step, info)
        (_loss(p) + (means2d * p["means"][:, :2]).sum() * 1e-3).backward()
        for o in stepping:
            o.step()
            o.zero_grad(set_to_none=True)
        dens.post_backward(p, opts, step, info)
        store.check_aligned()
    return opts, store.num_gaussians


def test_shared_adam_matches_per_entry_adams_through_densification():
    a, b = _store(), _store()
    n0 = a.num_gaussians
    opts_a, n_a = _train(a, shared=False)
    opts_b, n_b = _train(b, shared=True)
    assert n_a == n_b and n_a != n0  # densification did change the rows, the same way
    for k in a.params:
        pa, pb = a.params[k], b.params[k]
        torch.testing.assert_close(pb, pa, rtol=1e-5, atol=1e-6)
        sa, sb = opts_a[k].state[pa], opts_b[k].state[pb]
        for key in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(sb[key], sa[key], rtol=1e-5, atol=1e-9)
        assert float(sb["step"]) == float(sa["step"])


def test_shared_adam_is_not_trivially_equal():
    """The comparison above can fail: a different learning rate on one entry shows."""
    a, b = _store(), _store()
    b.lrs["feat"] *= 2
    _train(a, shared=False)
    _train(b, shared=True)
    assert not torch.allclose(a.params["feat"], b.params["feat"], rtol=1e-4, atol=1e-6)


def _module(with_head_group: bool = True) -> PanopticSplatting:
    m = PanopticSplatting(Gaussian3D(), rasterizer=None, max_steps=10,
                          means_lr_final_ratio=0.1)
    g = torch.Generator().manual_seed(1)
    m.init_gaussians(torch.rand(30, 3, generator=g), torch.rand(30, 3, generator=g), 1.0)
    if with_head_group:  # a network group, as a head adds (its own lr and eps)
        m.heads["toy"] = torch.nn.Linear(3, 2)
        m.heads["toy"].lr = 1e-2
    return m


def test_module_builds_one_adam_with_groups_and_means_schedule():
    m = _module()
    opts, scheds = m.configure_optimizers()
    assert len(opts) == 1 and len(scheds) == 1
    opt = opts[0]
    names = [g.get("name") for g in opt.param_groups]
    assert names == list(m.store.params) + [None]
    for g in opt.param_groups[:-1]:
        assert g["lr"] == m.store.lrs[g["name"]] and g["eps"] == 1e-15
    assert opt.param_groups[-1]["lr"] == 1e-2 and opt.param_groups[-1]["eps"] == 1e-8
    for _ in range(5):
        opt.step()  # no gradients: a no-op, but the order torch expects
        scheds[0].step()
    lrs = {g.get("name"): g["lr"] for g in opt.param_groups}
    assert lrs["means"] == pytest.approx(m.store.lrs["means"] * 0.1 ** 0.5)
    for k in m.store.params:
        if k != "means":
            assert lrs[k] == m.store.lrs[k]
    assert lrs[None] == 1e-2


def test_old_layout_checkpoint_resumes_exactly():
    """Per-entry Adams + a head Adam + the means' LambdaLR, 3 steps, saved; converted and
    loaded into the shared Adam; 3 more steps on both -> the same parameters."""
    ref, new = _module(), _module()
    new.load_state_dict(ref.state_dict())
    old_store_opts = ref.store.make_optimizers()
    per_entry = list(old_store_opts.values())
    head_opt = torch.optim.Adam([{"params": list(ref.heads["toy"].parameters()), "lr": 1e-2}])
    ratio, steps = 0.1, 10
    sched = torch.optim.lr_scheduler.LambdaLR(old_store_opts["means"], lambda k: ratio ** min(k / steps, 1))
    old_opts = per_entry + [head_opt]

    def step(module, opts, scheds):
        loss = _loss(module.store.params) + module.heads["toy"](
            module.store.params["means"]).square().sum()
        loss.backward()
        for o in opts:
            o.step()
            o.zero_grad(set_to_none=True)
        for s in scheds:
            s.step()

    for _ in range(3):
        step(ref, old_opts, [sched])
    buf = io.BytesIO()  # through bytes as a checkpoint file: state_dict() shares tensors
    torch.save({"optimizer_states": [o.state_dict() for o in old_opts],
                "lr_schedulers": [sched.state_dict()]}, buf)
    buf.seek(0)
    ckpt = torch.load(buf)
    new.load_state_dict(ref.state_dict())
    upgrade_optimizer_layout(ckpt, list(new.store.params), {"fused": True})
    opts, scheds = new.configure_optimizers()
    opts[0].load_state_dict(ckpt["optimizer_states"][0])
    scheds[0].load_state_dict(ckpt["lr_schedulers"][0])
    for _ in range(3):
        step(ref, old_opts, [sched])
        step(new, opts, scheds)
    for k, v in ref.state_dict().items():
        torch.testing.assert_close(new.state_dict()[k], v, rtol=1e-5, atol=1e-7)
    means = list(new.store.params).index("means")
    assert opts[0].param_groups[means]["lr"] == pytest.approx(
        old_store_opts["means"].param_groups[0]["lr"])
    assert opts[0].param_groups[means]["lr"] < new.store.lrs["means"]  # the decay resumed


def test_foreign_optimizer_layout_is_refused_with_a_message():
    m = _module(with_head_group=False)
    ckpt = {"optimizer_states": [torch.optim.Adam([torch.zeros(1)]).state_dict()] * 3}
    with pytest.raises(ValueError, match="one per store entry"):
        upgrade_optimizer_layout(ckpt, list(m.store.params), {})
