"""head.label_filter_px: label probabilities guided-filtered by the RGB render (psplat/heads/label_filter.py)."""

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from psplat.heads.instance import InstanceHead
from psplat.heads.label_filter import DEFAULT_EPS, DEFAULT_RADIUS_PX, filter_probabilities, guided_filter
from psplat.heads.semantic import SemanticHead


def _brute_force(guide: np.ndarray, src: np.ndarray, r: int, eps: float) -> np.ndarray:
    """He et al.'s definition, pixel by pixel in float64: per window (clipped at the edges) the
    ridge regression src ~ a . guide + b with penalty |w| eps |a|^2, solved by least squares on
    the augmented system; each output pixel averages a_k . I_i + b_k over the windows holding it."""
    k, h, w = guide.shape
    coef = {}
    for y in range(h):
        for x in range(w):
            ys, xs = slice(max(0, y - r), y + r + 1), slice(max(0, x - r), x + r + 1)
            I = guide[:, ys, xs].reshape(k, -1).T  # [n, K]
            n = I.shape[0]
            A = np.vstack([np.hstack([I, np.ones((n, 1))]),
                           np.hstack([np.sqrt(n * eps) * np.eye(k), np.zeros((k, 1))])])
            sols = []
            for p in src:
                rhs = np.concatenate([p[ys, xs].ravel(), np.zeros(k)])
                sols.append(np.linalg.lstsq(A, rhs, rcond=None)[0])
            coef[y, x] = np.stack(sols)  # [C, K + 1]
    out = np.zeros(src.shape)
    for y in range(h):
        for x in range(w):
            cs = [coef[yy, xx] for yy in range(max(0, y - r), min(h, y + r + 1))
                  for xx in range(max(0, x - r), min(w, x + r + 1))]
            m = np.mean(cs, axis=0)
            out[:, y, x] = m[:, :k] @ guide[:, y, x] + m[:, k]
    return out


def test_guided_filter_matches_the_brute_force_definition():
    g = torch.Generator().manual_seed(0)
    guide = torch.rand(3, 7, 9, generator=g, dtype=torch.float64)
    src = torch.rand(5, 7, 9, generator=g, dtype=torch.float64)
    got = guided_filter(guide, src, radius=2, eps=1e-2, chunk=2)  # chunks of 2 of 5 channels
    ref = _brute_force(guide.numpy(), src.numpy(), 2, 1e-2)
    np.testing.assert_allclose(got.double().numpy(), ref, atol=2e-5)


def test_flat_guide_is_a_box_mean_and_channels_keep_summing_to_one():
    src = torch.softmax(torch.randn(4, 8, 8, generator=torch.Generator().manual_seed(1)), 0)
    out = guided_filter(torch.full((3, 8, 8), 0.5), src, radius=1, eps=1e-4)
    box = lambda x: torch.nn.functional.avg_pool2d(x[None], 3, 1, 1, count_include_pad=False)[0]
    # no colour variance: a = 0, so b = the window mean and the output its window mean again
    assert torch.allclose(out, box(box(src)), atol=1e-5)
    out = guided_filter(torch.rand(3, 8, 8), src, radius=2, eps=1e-3)
    assert torch.allclose(out.sum(0), torch.ones(8, 8), atol=1e-4)


def _step(h: int, w: int, colour_col: int, label_col: int, p: float = 0.9):
    """rgb [h, w, 3] with a colour edge before column colour_col, probs [h, w, 2] with class 0
    (probability p) left of label_col and class 1 from it."""
    rgb = torch.zeros(h, w, 3)
    rgb[:, colour_col:] = torch.tensor([0.9, 0.6, 0.2])
    probs = torch.zeros(h, w, 2)
    probs[:, :label_col, 0], probs[:, label_col:, 1] = p, p
    probs[:, :label_col, 1], probs[:, label_col:, 0] = 1 - p, 1 - p
    return rgb, probs


def test_a_label_edge_snaps_to_the_colour_edge():
    """Colour edge between columns 9 and 10; the labels' edge is 1 px off (columns 0..8 class 0):
    filtered, every column left of the colour edge is class 0 and every one right of it class 1
    (the filter pulls a boundary about r / 3 px; 2 px off needs r = 6)."""
    h, w = 12, 20
    rgb, probs = _step(h, w, colour_col=10, label_col=9)
    assert (probs.argmax(-1)[:, 9] == 1).all()  # one column wrong before
    out = filter_probabilities(probs, rgb, radius=4, eps=1e-4)
    assert (out.argmax(-1)[:, :10] == 0).all() and (out.argmax(-1)[:, 10:] == 1).all()
    assert torch.allclose(out.sum(-1), torch.ones(h, w), atol=1e-5) and out.min() >= 0
    assert filter_probabilities(probs, rgb, None, 1e-4) is probs  # off


def test_heads_refine_their_predictions_only():
    rgb, p = _step(12, 20, colour_col=10, label_col=9, p=0.8)
    sem = SemanticHead(num_classes=3, filter_radius_px=4)
    maps = {"rgb": rgb, "semantic_logp": p.log(), "semantic": p.argmax(-1) + 1}
    sem.refine(maps)
    assert (maps["semantic"][:, :10] == 1).all() and (maps["semantic"][:, 10:] == 2).all()
    assert torch.equal(maps["semantic_logp"], p.log())  # the model's own, for any loss
    ins = InstanceHead(num_queries=2, filter_radius_px=4)
    maps = {"rgb": rgb, "instance_probs": p.clone(), "instance": p.argmax(-1) + 1}
    ins.refine(maps)
    assert (maps["instance"][:, :10] == 1).all() and (maps["instance"][:, 10:] == 2).all()
    assert torch.allclose(maps["instance_probs"].sum(-1), torch.ones(12, 20), atol=1e-5)
    off = {"rgb": rgb, "instance_probs": p.clone(), "instance": p.argmax(-1) + 1}
    InstanceHead(num_queries=2, filter_radius_px=None).refine(off)
    assert torch.equal(off["instance_probs"], p)


def test_bad_options_are_errors_that_name_the_key():
    with pytest.raises(ValueError, match="head.label_filter_px"):
        SemanticHead(num_classes=3, filter_radius_px=0)
    with pytest.raises(ValueError, match="head.label_filter_eps"):
        InstanceHead(num_queries=2, filter_radius_px=3, filter_eps=0.0)


def test_conf_defaults_are_the_code_defaults():
    conf = OmegaConf.load("conf/head/panoptic.yaml")
    assert conf.label_filter_px == DEFAULT_RADIUS_PX and conf.label_filter_eps == DEFAULT_EPS


def test_the_module_refines_in_eval_mode_only(tmp_path):
    """A real module on the tiny reliability scene: eval-mode renders carry the filtered labels
    (the semantic head's refine of the training-mode maps), training-mode renders the model's own."""
    from hydra import compose, initialize_config_dir

    from psplat.data.views import device_view
    from psplat.train.job import build_module, load_scene_from_config
    from tests.reliability.scenes import build_scene
    from tests.reliability.test_run_guards import CONF

    root = build_scene(tmp_path / "scene")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[
            "data=scannet", f"data.root={root}", "data.image_size=null", "data.init.max_points=800",
            "head.num_queries=4", "head.label_filter_px=3"])
    scene = load_scene_from_config(cfg)
    module = build_module(cfg, scene)
    view = device_view(scene, scene.test_ids[0], "cpu")
    with torch.no_grad():
        module.train()
        raw = module.render(view)
        module.eval()
        got = module.render(view)
    expect = {k: raw[k].clone() for k in ("rgb", "semantic_logp", "semantic", "instance_probs", "instance")}
    module.heads["semantic"].refine(expect)
    module.heads["instance"].refine(expect)
    assert not torch.equal(expect["instance"], raw["instance"])  # the filter does change labels here
    assert torch.equal(got["semantic"], expect["semantic"]) and torch.equal(got["instance"], expect["instance"])
    assert torch.allclose(got["semantic_logp"], raw["semantic_logp"])  # the loss' input is untouched
    assert torch.equal(raw["instance_probs"].argmax(-1) + 1, raw["instance"])  # training: not filtered


def test_large_views_use_the_fast_filter_and_still_snap():
    from psplat.heads.label_filter import FULL_SIZE_MAX_PX, auto_subsample

    assert auto_subsample(120, 160) == 1 and auto_subsample(240, 320) == 1
    assert auto_subsample(480, 640) == 2 and auto_subsample(960, 1280) == 4
    assert 480 * 640 / auto_subsample(480, 640) ** 2 <= FULL_SIZE_MAX_PX
    # The snap test at twice the size, solved at half size (s = 2): the labels' edge 2 px
    # (1 px at the solved size) left of the colour edge at column 20.
    h, w = 24, 40
    rgb, probs = _step(h, w, colour_col=20, label_col=18)
    out = guided_filter(rgb.permute(2, 0, 1), probs.permute(2, 0, 1), radius=8, eps=1e-4, subsample=2)
    label = out.argmax(0)
    assert (label[:, :20] == 0).all() and (label[:, 20:] == 1).all()
    assert torch.allclose(out.sum(0), torch.ones(h, w), atol=1e-4)
    # odd sizes: the solved grid covers every pixel
    odd = guided_filter(torch.rand(3, 25, 41), torch.rand(2, 25, 41), radius=6, eps=1e-3, subsample=3)
    assert odd.shape == (2, 25, 41) and torch.isfinite(odd).all()
