"""The warp term inside training: what it moves (labels only), when it runs, the reduced-resolution
neighbour render, and a planted wrong label in one view corrected through a consistent one."""

import pytest
import torch

from psplat.bases.gs3d import Gaussian3D
from psplat.heads.semantic import SemanticHead
from psplat.losses.criterion import Criterion, WarpConfig, _resize_depth
from psplat.model.module import PanopticSplatting
from psplat.rasterizers.torch_3dgs import TorchRasterizer

H, W, F = 12, 16, 12.0
K = torch.tensor([[F, 0.0, W / 2], [0.0, F, H / 2], [0.0, 0.0, 1.0]])
PLANE_Z = 2.0
FLOATER = (0.6, 0.0, 0.4)  # in front of camera B (x = 0.6), outside A's frustum (u = 26 > W)


def _pose(tx: float) -> torch.Tensor:
    c2w = torch.eye(4)
    c2w[0, 3] = tx
    return c2w


def _view(tx: float) -> dict:
    # Sensor depth of the plane (a spurious floater is not in the sensor's depth).
    return {"image": torch.zeros(H, W, 3), "depth": torch.full((H, W), PLANE_Z), "K": K.clone(),
            "c2w": _pose(tx)}


def _module(floater_class: int, seed: int = 0) -> PanopticSplatting:
    """A plane of class 0 at z = 2 and one small opaque floater of `floater_class` near B."""
    torch.manual_seed(seed)
    xs, ys = torch.meshgrid(torch.arange(-2.5, 2.51, 0.1), torch.arange(-1.5, 1.51, 0.1), indexing="ij")
    plane = torch.stack([xs.flatten(), ys.flatten(), torch.full((xs.numel(),), PLANE_Z)], -1)
    points = torch.cat([plane, torch.tensor([FLOATER])])
    head = SemanticHead(num_classes=3, feature_dim=4, hidden_dim=8, seed=seed)
    m = PanopticSplatting(Gaussian3D(), TorchRasterizer(kernel="torch"), heads={"semantic": head},
                          criterion=Criterion({"rgb": 1.0, "sem": 1.0, "warp": 1.0}))
    m.init_gaussians(points, torch.full_like(points, 0.5), 1.0)
    p = m.store.params
    with torch.no_grad():
        p["scales"][:] = torch.log(torch.tensor(0.08))
        p["scales"][-1] = torch.log(torch.tensor(0.03))
        p["opacities"][:] = torch.logit(torch.tensor(0.95))
    # Plant the labels: per-Gaussian cross-entropy on the features and the decoder.
    target = torch.zeros(points.shape[0], dtype=torch.long)
    target[-1] = floater_class
    opt = torch.optim.Adam([p["sem_feat"], *head.parameters()], lr=0.05)
    for _ in range(200):
        opt.zero_grad()
        logp = torch.log(head.gaussian_label_distribution(p["sem_feat"]))
        torch.nn.functional.nll_loss(logp, target).backward()
        opt.step()
    return m


def _floater_pixels(m: PanopticSplatting) -> torch.Tensor:
    """[H, W] bool: B's pixels the floater covers (alpha there comes mostly from it)."""
    with torch.no_grad():
        full = m.render(_view(0.6))["alpha"]
        p = m.store.params
        keep = p["opacities"].clone()
        p["opacities"][:-1] = -30.0  # the floater alone
        only = m.render(_view(0.6))["alpha"]
        p["opacities"].copy_(keep)
    assert full.min() > 0.9  # the plane covers every pixel of B
    return only > 0.5


def test_warp_gradient_reaches_the_labels_only():
    m = _module(floater_class=1)
    m.train()
    a = dict(_view(0.0), neighbour=_view(0.6))
    maps = m.render(a)
    terms = m.criterion.warp_terms(maps, a, m.render_labels)
    assert terms["warp"] > 0.05 and 0.3 < float(terms["warp_valid"]) <= 1.0
    terms["warp"].backward()
    p = m.store.params
    assert p["sem_feat"].grad is not None and p["sem_feat"].grad.abs().sum() > 0
    assert any(q.grad is not None and q.grad.abs().sum() > 0 for q in m.heads["semantic"].parameters())
    for name in ("means", "scales", "quats", "opacities", "colors"):
        assert p[name].grad is None, name  # geometry and colour are held fixed by the term


def test_label_render_matches_the_full_render_and_scales_its_intrinsics():
    m = _module(floater_class=1)
    m.train()
    b = _view(0.6)
    full = m.render(b)
    labels = m.render_labels(b, "semantic")
    assert torch.allclose(labels["semantic_logp"], full["semantic_logp"], atol=1e-5)
    assert torch.allclose(labels["depth"], full["depth"], atol=1e-5)
    half = m.render_labels(b, "semantic", 0.5)
    assert half["semantic_logp"].shape == (H // 2, W // 2, 2) and half["depth"].shape == (H // 2, W // 2)
    # by hand: the image rectangle [0, W] x [0, H] maps onto [0, W/2] x [0, H/2]
    assert torch.allclose(half["K"], torch.tensor([[F / 2, 0, W / 4], [0, F / 2, H / 4], [0, 0, 1.0]]))
    # the floater sits at B's image centre at both resolutions
    assert half["semantic"][H // 4 - 1: H // 4 + 1, W // 4 - 1: W // 4 + 1].eq(2).all()
    assert full["semantic"][H // 2 - 1: H // 2 + 1, W // 2 - 1: W // 2 + 1].eq(2).all()
    with pytest.raises(ValueError, match="loss.warp.scale"):
        m.render_labels(b, "semantic", 0.0)


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_a_wrong_label_seen_in_one_view_is_corrected_by_a_consistent_neighbour(scale):
    """B sees a floater labelled 1 in front of the class-0 plane; A (which cannot see it) shows
    the plane's class there. The warp term from A to B alone relabels the floater, moves no
    Gaussian, and leaves the plane's labels as they were."""
    m = _module(floater_class=1)
    m.train()
    covered = _floater_pixels(m)
    assert covered.sum() >= 4
    with torch.no_grad():
        before = m.render(_view(0.6))["semantic"]
    assert before[covered].eq(2).all()  # class ids are 1-based: label 1 -> id 2
    geometry = {k: m.store.params[k].detach().clone() for k in ("means", "scales", "quats", "opacities")}
    c = Criterion({"warp": 1.0}, warp=WarpConfig(scale=scale))
    p = m.store.params
    opt = torch.optim.Adam([p["sem_feat"], *m.heads["semantic"].parameters()], lr=0.02)
    a = dict(_view(0.0), neighbour=_view(0.6))
    for _ in range(60):
        opt.zero_grad()
        c.warp_terms(m.render(a), a, m.render_labels)["warp"].backward()
        opt.step()
    with torch.no_grad():
        after = m.render(_view(0.6))["semantic"]
        labels = m.heads["semantic"].gaussian_label_distribution(p["sem_feat"]).argmax(-1)
    assert after[covered].eq(1).all()  # corrected to the plane's class
    assert labels[-1] == 0 and labels[:-1].eq(0).all()
    for k, v in geometry.items():
        assert torch.equal(m.store.params[k], v), k


def test_a_consistent_pair_leaves_the_labels_alone():
    """The same scene with the floater labelled like the plane: nothing to correct, the term is ~0."""
    m = _module(floater_class=0)
    m.train()
    a = dict(_view(0.0), neighbour=_view(0.6))
    loss = m.criterion.warp_terms(m.render(a), a, m.render_labels)["warp"]
    assert float(loss) < 0.02


def test_schedule_start_and_every():
    cfg = WarpConfig(start_step=10, every=3)
    assert [s for s in range(25) if cfg.active_at(s)] == [10, 13, 16, 19, 22]
    assert WarpConfig().active_at(0) and WarpConfig().active_at(7) and cfg.active_at(None)
    with pytest.raises(ValueError, match="loss.warp.start_step"):
        WarpConfig(every=0)
    with pytest.raises(ValueError, match="loss.warp.scale"):
        WarpConfig(scale=1.5)


def test_no_neighbour_render_on_steps_the_term_skips():
    calls = []

    def render(view, key, scale):
        calls.append(key)
        raise AssertionError("rendered on a skipped step")

    class _Part:
        def losses(self, maps, view):
            return {}

        geometry_losses = losses

    c = Criterion({"rgb": 1.0, "warp": 1.0}, warp=WarpConfig(start_step=5, every=2))
    maps = {"rgb": torch.rand(H, W, 3, requires_grad=True)}
    view = {"image": torch.rand(H, W, 3), "neighbour": {}}
    for step in (0, 4, 6):
        terms = c.terms(maps, view, {"semantic": _Part()}, _Part(), render, step=step)
        assert "warp" not in terms
    assert calls == []


def test_resize_depth_is_a_nearest_lookup_of_pixel_centres():
    d = torch.arange(16.0).reshape(4, 4)
    # by hand: the 2x2 pixel centres (0.5, 0.5)*2 = (1, 1) etc. fall on source pixels 1 and 3
    assert _resize_depth(d, (2, 2)).tolist() == [[5.0, 7.0], [13.0, 15.0]]
    assert _resize_depth(d, (4, 4)) is d
