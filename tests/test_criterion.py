"""The criterion: loss weighting in one place, and the warp term's wiring (depth source, neighbour render)."""

import pytest
import torch

from psplat.losses import criterion as crit
from psplat.losses.criterion import Criterion, WarpConfig, warp_depth


class _Part:
    """A head / base stand-in that returns planted terms."""

    def __init__(self, terms):
        self._terms = terms

    def losses(self, maps, view):
        return self._terms

    geometry_losses = losses


def _maps_view(h=12, w=14):
    torch.manual_seed(0)
    rgb = torch.rand(h, w, 3, requires_grad=True)
    return {"rgb": rgb}, {"image": torch.rand(h, w, 3)}


def test_total_is_the_weighted_sum_of_the_terms_with_gradient():
    maps, view = _maps_view()
    x = torch.tensor([2.0, 3.0], requires_grad=True)
    heads = {"a": _Part({"sem": x[0] ** 2, "logged_only": torch.tensor(7.0)})}
    base = _Part({"depth": x[1] * 5.0})
    c = Criterion({"rgb": 0.5, "sem": 2.0, "depth": 0.1}, ssim_lambda=0.2)
    total, terms = c(maps, view, heads, base)
    # by hand: rgb = 0.8 L1 + 0.2 (1 - SSIM), from the criterion's own logged parts
    rgb = 0.8 * terms["l1"] + 0.2 * terms["dssim"]
    assert float(terms["rgb"]) == pytest.approx(float(rgb), rel=1e-6)
    expected = 0.5 * float(rgb) + 2.0 * 4.0 + 0.1 * 15.0
    assert float(total) == pytest.approx(expected, rel=1e-6)
    total.backward()
    assert x.grad.tolist() == pytest.approx([2.0 * 2 * 2.0, 0.1 * 5.0])  # d/dx of the weighted terms
    assert "logged_only" in terms  # no gradient: logged, never weighted (no weight needed)


def test_a_term_without_weight_is_an_error_naming_the_key():
    maps, view = _maps_view()
    heads = {"a": _Part({"mystery": torch.tensor(1.0, requires_grad=True)})}
    with pytest.raises(KeyError, match=r"mystery.*loss.weights"):
        Criterion({"rgb": 1.0})(maps, view, heads, _Part({}))


def test_zero_weight_keeps_the_term_out_of_the_gradient():
    maps, view = _maps_view()
    x = torch.tensor(3.0, requires_grad=True)
    total, _ = Criterion({"rgb": 0.0, "sem": 0.0})(maps, view, {"a": _Part({"sem": x * x})}, _Part({}))
    total.backward()
    assert float(x.grad) == 0.0 and float(total) == 0.0


def test_warp_depth_modes_by_hand():
    sensor = torch.tensor([[0.0, 2.0], [3.0, 0.0]])
    rendered = torch.tensor([[1.5, 2.5], [3.5, 4.5]], requires_grad=True)
    assert torch.equal(warp_depth(sensor, rendered, "sensor"), sensor)
    r = warp_depth(sensor, rendered, "rendered")
    assert torch.equal(r, rendered.detach()) and not r.requires_grad
    assert warp_depth(sensor, rendered, "sensor_then_rendered").tolist() == [[1.5, 2.0], [3.0, 4.5]]
    with pytest.raises(ValueError, match="loss.warp.depth"):
        warp_depth(sensor, rendered, "lidar")
    with pytest.raises(ValueError, match="loss.warp.depth"):
        WarpConfig(depth="lidar")


@pytest.mark.parametrize("mode", ["sensor", "rendered", "sensor_then_rendered"])
def test_warp_term_wiring(monkeypatch, mode):
    """The neighbour is rendered with the semantic head only, and each view's depth follows loss.warp.depth."""
    h, w, c = 3, 4, 2
    sensor_m = torch.tensor([[0.0, 1.0, 1.0, 1.0]] * h)
    sensor_n = torch.full((h, w), 2.0)
    sensor_n[0, 0] = 0.0
    rendered_m, rendered_n = torch.full((h, w), 5.0), torch.full((h, w), 6.0)
    alpha = torch.tensor([[0.9, 0.4, 0.9, 0.9]] * h)
    sem_m = torch.log_softmax(torch.randn(h, w, c), -1)
    sem_n = torch.log_softmax(torch.randn(h, w, c), -1)
    calls, seen = [], {}

    def render(view, key, scale):
        calls.append((key, scale))
        return {"depth": rendered_n, "semantic_logp": sem_n}

    def fake_warp_loss(sm, dm, Km, cm, sn, Kn, cn, depth_n=None, occlusion_tol=None, valid_m=None, distance=None):
        seen.update(depth_m=dm, depth_n=depth_n, tol=occlusion_tol, valid=valid_m, distance=distance,
                    sm=sm, sn=sn)
        return torch.tensor(0.25, requires_grad=True), {"valid_fraction": 0.5}

    # the name the criterion calls (patching psplat.losses.warp would not reach it)
    monkeypatch.setattr(crit, "warp_loss", fake_warp_loss)
    K, c2w = torch.eye(3), torch.eye(4)
    view = {"depth": sensor_m, "K": K, "c2w": c2w,
            "neighbour": {"depth": sensor_n, "K": K, "c2w": c2w}}
    maps = {"depth": rendered_m, "semantic_logp": sem_m.requires_grad_(True), "alpha": alpha}
    cfg = WarpConfig(depth=mode, occlusion_tol=0.07, distance="l2", scale=0.5)
    terms = Criterion({"warp": 1.0}, warp=cfg).warp_terms(maps, view, render)
    assert calls == [("semantic", 0.5)]
    assert not seen["sm"].requires_grad  # this view's render is the target: no gradient
    assert torch.equal(seen["depth_m"], warp_depth(sensor_m, rendered_m, mode))
    assert torch.equal(seen["depth_n"], warp_depth(sensor_n, rendered_n, mode))
    assert seen["tol"] == 0.07 and seen["distance"] == "l2"
    assert torch.equal(seen["valid"], alpha > crit.WARP_ALPHA_MIN)
    assert torch.allclose(seen["sm"], sem_m.exp()) and torch.allclose(seen["sn"], sem_n.exp())
    assert float(terms["warp"].detach()) == 0.25 and float(terms["warp_valid"]) == 0.5


def test_warp_runs_only_with_a_weight_a_neighbour_and_a_semantic_head():
    maps, view = _maps_view()
    called = []
    render = lambda v, key, scale: called.append(1)  # noqa: E731
    view = dict(view, neighbour={})
    Criterion({"rgb": 1.0, "warp": 0.0}).terms(maps, view, {"semantic": _Part({})}, _Part({}), render)
    Criterion({"rgb": 1.0, "warp": 1.0}).terms(maps, view, {"other": _Part({})}, _Part({}), render)
    assert not called
    c = Criterion({"rgb": 1.0, "warp": 1.0})
    assert c.neighbour_offsets({"semantic": None}) == [-2, -1, 1, 2] and c.neighbour_offsets({}) is None
    assert Criterion({"warp": 0.0}).neighbour_offsets({"semantic": None}) is None


def test_warp_defaults_equal_the_loss_config():
    from pathlib import Path

    import yaml

    raw = yaml.safe_load((Path(__file__).resolve().parents[1] / "conf" / "loss" / "default.yaml").read_text())
    assert WarpConfig.from_mapping(raw["warp"]) == WarpConfig()


def test_sensor_depth_l1_skips_pixels_the_render_barely_covers():
    """depth = Σwz / max(α, ε) is meaningless where α is small: those pixels carry no depth loss."""
    from psplat.bases.surfel import DEPTH_ALPHA_MIN, surface_losses

    h, w = 6, 7
    sensor = torch.full((h, w), 2.0)
    sensor[0, 0] = 0.0  # no sensor depth here
    alpha = torch.full((h, w), 0.9)
    alpha[:, :3] = DEPTH_ALPHA_MIN  # at the threshold: left out
    depth = torch.full((h, w), 2.5)
    depth[:, :3] = 50.0  # a faint fringe's huge "depth"
    depth.requires_grad_(True)
    K = torch.tensor([[10.0, 0, 3.5], [0, 10.0, 3.0], [0, 0, 1]])
    terms = surface_losses(depth, alpha, torch.zeros(h, w, 3), sensor, K)
    assert float(terms["depth"]) == pytest.approx(0.5)  # by hand: |2.5 - 2| on the covered pixels only
    terms["depth"].backward()
    assert not depth.grad[:, :3].any() and depth.grad[:, 3:].abs().sum() > 0


def test_warp_takes_the_key_of_its_channels_from_config(monkeypatch):
    """loss.warp.head / loss.warp.logp_map: a head keyed `labels` is warped like `semantic` was."""
    h, w = 12, 14  # SSIM's window needs a few pixels
    logp_m = torch.log_softmax(torch.randn(h, w, 3), -1)
    logp_n = torch.log_softmax(torch.randn(h, w, 3), -1).requires_grad_(True)
    calls, seen = [], {}

    def render(view, key, scale):
        calls.append(key)
        return {"depth": torch.full((h, w), 2.0), "labels_logp": logp_n}

    def fake_warp_loss(sm, dm, Km, cm, sn, Kn, cn, **kw):
        seen.update(sm=sm, sn=sn)
        return (sn * 0).sum() + 0.5, {"valid_fraction": 1.0}

    monkeypatch.setattr(crit, "warp_loss", fake_warp_loss)
    K, c2w = torch.eye(3), torch.eye(4)
    maps = {"rgb": torch.rand(h, w, 3, requires_grad=True), "depth": torch.full((h, w), 2.0),
            "labels_logp": logp_m.requires_grad_(True), "alpha": torch.ones(h, w)}
    view = {"image": torch.rand(h, w, 3), "depth": torch.full((h, w), 2.0), "K": K, "c2w": c2w,
            "neighbour": {"depth": torch.full((h, w), 2.0), "K": K, "c2w": c2w}}
    c = Criterion({"rgb": 1.0, "warp": 1.0}, warp=WarpConfig(head="labels", logp_map="labels_logp"))
    c.check_heads({"labels": _Part({})})  # provided: no error
    terms = c.terms(maps, view, {"labels": _Part({})}, _Part({}), render)
    assert calls == ["labels"] and float(terms["warp"]) == 0.5
    assert torch.allclose(seen["sm"], logp_m.exp()) and torch.allclose(seen["sn"], logp_n.exp())
    assert c.required_maps({"labels": None}) == {"rgb", "labels_logp", "depth", "alpha"}
    # the head renders no such map: an error naming the key, not a silent zero
    with pytest.raises(KeyError, match="loss.warp.logp_map=labels_logp"):
        c.warp_terms({k: v for k, v in maps.items() if k != "labels_logp"}, view, render)


def test_a_warp_term_without_its_head_fails_at_build_time():
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from psplat.train.job import build_criterion

    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        paper = compose(config_name="train")  # the defaults: warp on, head key `semantic`
        moved = compose(config_name="train", overrides=["loss.warp.head=labels"])
        off = compose(config_name="train", overrides=["loss.warp.head=labels", "loss.weights.warp=0"])
    build_criterion(paper, {"semantic": None, "instance": None})
    build_criterion(paper, {})  # no heads at all (head=none): nothing to warp, the term is off
    with pytest.raises(ValueError, match=r"head keyed 'labels' \(loss.warp.head.*\['instance', 'semantic'\]"):
        build_criterion(moved, {"semantic": None, "instance": None})
    build_criterion(off, {"semantic": None})  # a weight of 0: no warp term, no check
