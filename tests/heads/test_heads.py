import math

import torch

from psplat.bases import Gaussian3D, GaussianStore
from psplat.core.cameras import Camera
from psplat.heads.instance import InstanceHead, InstanceQueries, quat_to_rotmat
from psplat.predict.fusion import panoptic_fusion
from psplat.heads.semantic import SemanticHead
from psplat.rasterizers import TorchRasterizer


def _scene(n=300, seed=0):
    g = torch.Generator().manual_seed(seed)
    # Gaussians in front of the camera and some far to the side / behind (outside the frustum).
    pts = torch.cat([torch.rand(n, 3, generator=g) * torch.tensor([2.0, 1.5, 1.0]) + torch.tensor([-1.0, -0.75, 2.0]),
                     torch.rand(n // 2, 3, generator=g) * 2 + torch.tensor([0.0, 0.0, -5.0])])
    cols = torch.rand(pts.shape[0], 3, generator=g)
    store = GaussianStore()
    base = Gaussian3D()
    for k, init in base.init_params(pts, cols, 1.0).items():
        store.add(k, init.value, init.lr)
    cam = Camera(torch.eye(4), torch.tensor([[40.0, 0, 24], [0, 40.0, 18], [0, 0, 1]]), 48, 36)
    return store, base, pts, cam


def test_attention_matches_formula():
    q = InstanceQueries(1, 2)
    with torch.no_grad():
        q.features.copy_(torch.tensor([[1.0, 2.0]]))
        q.means.copy_(torch.tensor([[1.0, 0.0, 0.0]]))
        q.log_scales.copy_(torch.log(torch.tensor([[0.5, 1.0, 2.0]])))
    p = torch.tensor([[2.0, 0.0, 0.0], [1.0, 0.0, 4.0]])
    f = torch.tensor([[0.5, 0.0], [0.0, -1.0]])
    a = q.attention(p, f)
    # point 0: m² = (1/0.5)² = 4 -> exp(-2); S = sigmoid(0.5)
    # point 1: m² = (4/2)² = 4 -> exp(-2); S = sigmoid(-2)
    expect = torch.tensor([[torch.sigmoid(torch.tensor(0.5)) * math.exp(-2)],
                           [torch.sigmoid(torch.tensor(-2.0)) * math.exp(-2)]])
    assert torch.allclose(a, expect, atol=1e-6)
    # a rotated query: 90° about z swaps the x and y axes
    with torch.no_grad():
        q.quats.copy_(torch.tensor([[math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)]]))
    r = quat_to_rotmat(q.quats)[0]
    assert torch.allclose(r @ torch.tensor([1.0, 0, 0]), torch.tensor([0.0, 1, 0]), atol=1e-6)
    m2 = q.mahalanobis_sq(torch.tensor([[1.0, 1.0, 0.0]]))  # offset along y = the query's x axis
    assert torch.allclose(m2, torch.tensor([[4.0]]), atol=1e-5)


def test_local_and_global_attention_give_the_same_renders():
    store, base, pts, cam = _scene()
    rast = TorchRasterizer()
    heads = {}
    for mode in ("local", "global"):
        torch.manual_seed(0)
        head = InstanceHead(num_queries=8, feature_dim=4, attention=mode, thing_ids=(1,))
        init = head.init_params(pts)
        heads[mode] = (head, init["ins_feat"].value.clone().requires_grad_(True))
    heads["global"][0].load_state_dict(heads["local"][0].state_dict())
    geom = base.activate(store.params)
    proj = rast.project(geom.means, geom.quats, geom.scales, geom.opacities, cam)
    assert 0 < proj.ids.numel() < pts.shape[0]  # some Gaussians are outside the frustum
    outs, grads = {}, {}
    for mode, (head, feat) in heads.items():
        ch = head.gaussian_channels({"ins_feat": feat}, geom, proj.ids)
        out = rast.render(proj, ch).channels
        out.square().sum().backward(retain_graph=True)
        outs[mode], grads[mode] = out, feat.grad.clone()
    assert torch.allclose(outs["local"], outs["global"], atol=1e-6)
    assert torch.allclose(grads["local"], grads["global"], atol=1e-6)
    # Gaussians outside the frustum get no gradient either way.
    outside = torch.ones(pts.shape[0], dtype=torch.bool)
    outside[proj.ids] = False
    assert grads["global"][outside].abs().max() == 0


def test_label_blending_blends_distributions():
    store, base, pts, cam = _scene()
    head = SemanticHead(num_classes=5, blend="label")
    store.add("sem_feat", head.init_params(pts)["sem_feat"].value, 1e-3)
    rast = TorchRasterizer()
    geom = base.activate(store.params)
    proj = rast.project(geom.means, geom.quats, geom.scales, geom.opacities, cam)
    ch = head.gaussian_channels(store.params, geom, proj.ids)
    assert torch.allclose(ch.sum(-1), torch.ones(ch.shape[0]), atol=1e-5)
    out = rast.render(proj, ch)
    # Σ_c S_c = Σ_i w_i = alpha at every pixel.
    assert torch.allclose(out.channels.sum(-1), out.alpha, atol=1e-5)
    maps = head.decode(out.channels)
    assert maps["semantic"].min() >= 1 and maps["semantic"].max() <= 4
    fb = SemanticHead(num_classes=5, blend="feature")
    assert fb.gaussian_channels(store.params, geom, proj.ids).shape[-1] == fb.feature_dim


def test_panoptic_fusion_zeroes_stuff_instances():
    sem = torch.tensor([[1, 5], [6, 2]])
    ins = torch.tensor([[3, 3], [4, 9]])
    s, i = panoptic_fusion(sem, ins, torch.tensor([5, 6]))
    assert torch.equal(i, torch.tensor([[0, 3], [4, 0]])) and torch.equal(s, sem)


def test_query_class_fusion_gives_each_query_one_class():
    from psplat.predict.fusion import query_class_fusion

    sem = torch.tensor([[5, 6], [1, 5]])  # 1 stuff; 5, 6 things
    probs = torch.zeros(2, 2, 2)
    probs[0, :, 0] = 1  # top row -> query 0
    probs[1, :, 1] = 1  # bottom row -> query 1
    s, i = query_class_fusion(sem, probs, torch.tensor([5, 6]), torch.tensor([5, 6]))
    # (0,1) says table but belongs to query 0, a chair query: it becomes (chair, 1), not a lone segment
    assert torch.equal(s, torch.tensor([[5, 5], [1, 6]]))
    assert torch.equal(i, torch.tensor([[1, 1], [0, 2]]))


def test_query_sigma_bound_projects_after_a_step_and_is_off_by_default():
    points = torch.rand(200, 3) * torch.tensor([6.0, 5.0, 2.8])
    bounded, free = InstanceQueries(4, 8), InstanceQueries(4, 8)
    bounded.init_from_points(points, sigma=0.5, max_sigma_ratio=1.5)
    free.init_from_points(points, sigma=0.5)
    for q in (bounded, free):
        # A step that would widen axis 0 of every query to 2 m and shrink axis 1 to 0.1 m.
        with torch.no_grad():
            q.log_scales[:, 0] = math.log(2.0)
            q.log_scales[:, 1] = math.log(0.1)
        q.clamp_scales_()
    assert torch.allclose(bounded.log_scales[:, 0].exp(), torch.full((4,), 0.75))
    assert torch.allclose(bounded.log_scales[:, 1].exp(), torch.full((4,), 0.1))  # shrinking is free
    assert torch.allclose(free.log_scales[:, 0].exp(), torch.full((4,), 2.0))
    # The bound travels in the state dict, so a resumed run keeps it.
    assert math.isclose(float(bounded.state_dict()["max_log_scale"].exp()), 0.75, rel_tol=1e-6)


def test_query_sigma_bound_rejects_non_positive_ratio():
    import pytest
    with pytest.raises(ValueError, match="query_max_sigma_ratio"):
        InstanceQueries(2, 4).init_from_points(torch.rand(10, 3), sigma=0.5, max_sigma_ratio=0.0)
