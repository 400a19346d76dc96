"""Exposure before and during training: gains read off the RGB-D overlap of views recover the
generator's planted per-frame gains, the initial Gaussians' colours come out at one exposure,
clipped pixels do not bias the closed-form gain, and the model never reaches rendering or labels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from psplat.model.appearance import ExposureGain
from psplat.multiview.exposure import estimate_log_gains, exposure_corrected
from psplat.train.job import build_module, load_scene_from_config

CONF = Path(__file__).resolve().parents[1] / "conf"


def _cfg(tmp_path, *overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=[
            "experiment=fast", "data.synthetic.width=48", "data.synthetic.height=36",
            "data.synthetic.num_frames=24", "data.synthetic.specular=1.0",
            f"data.cache_dir={tmp_path.parent / 'scene_cache'}", f"output_dir={tmp_path / 'run'}",
            "logger=none", "trainer.progress_bar=false", "data.init.max_points=3000",
            "appearance=gain", "appearance.prior=views", *overrides])


def _planted_log_gains(cfg, scene) -> np.ndarray:
    """The generator's own per-frame gains of the training frames, centred in log."""
    from psplat.data.scene_reader import default_split
    from psplat.data.synthetic.config import SyntheticSceneConfig
    from psplat.data.synthetic.generate import exposure_gains

    syn = {k: v for k, v in cfg.data.synthetic.items() if k != "noise"}
    config = SyntheticSceneConfig(**syn)
    _, test = default_split([str(i) for i in range(config.num_frames)])
    gains = exposure_gains(config, {int(t) for t in test})
    log = np.log(gains[[int(scene.frame_names[i]) for i in scene.train_ids]])
    return log - log.mean(0)


@pytest.fixture(scope="module")
def exposed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("exposed")
    cfg = _cfg(tmp, "data.synthetic.exposure_std=0.3")
    scene = load_scene_from_config(cfg)
    return cfg, scene, tmp


def test_gains_from_view_overlap_recover_the_planted_gains(exposed):
    cfg, scene, _ = exposed
    truth = _planted_log_gains(cfg, scene)
    est = estimate_log_gains(scene, scene.train_ids).numpy()
    assert truth.std() > 0.25  # the planted gains span ~0.5-2x
    # Highlights (specular=1) and 8-bit clipping are in these images; the median copes.
    assert np.sqrt(((est - truth) ** 2).mean()) < 0.03
    assert np.corrcoef(est.ravel(), truth.ravel())[0, 1] > 0.99


def test_even_exposure_gives_unit_gains(tmp_path):
    cfg = _cfg(tmp_path, "data.synthetic.exposure_std=0.0")
    scene = load_scene_from_config(cfg)
    est = estimate_log_gains(scene, scene.train_ids)
    assert est.abs().max() < 0.03


def test_initial_colours_come_out_at_one_exposure(exposed, tmp_path):
    # The same room without exposure changes has the same depth, hence the same initial points;
    # with the views prior, the exposed room's initial colours must match it (up to the
    # frames' common gain), and without it they must not.
    cfg, scene, tmp = exposed
    even_cfg = _cfg(tmp, "data.synthetic.exposure_std=0.0")
    even = load_scene_from_config(even_cfg)
    ref = torch.sigmoid(build_module(even_cfg, even).params["colors"].detach())

    def init_colours(*overrides):
        c = _cfg(tmp, "data.synthetic.exposure_std=0.3", *overrides)
        return torch.sigmoid(build_module(c, scene).params["colors"].detach())

    def error(colours):  # median |colour - reference| after one common per-channel gain
        common = (colours * ref).sum(0) / (colours * colours).sum(0)
        return float((colours * common - ref).abs().median())

    with_prior = init_colours()
    without = init_colours("appearance.prior=none")
    assert with_prior.shape == ref.shape == without.shape
    print("median colour error with / without the prior", error(with_prior), error(without))
    assert error(with_prior) < 0.01
    assert error(without) > 3 * error(with_prior)


def test_exposure_corrected_reads_image_over_gain():
    import dataclasses

    from psplat.data.frames import FrameStack

    @dataclasses.dataclass
    class Scene:
        images: object

    raw = (np.random.default_rng(0).random((2, 4, 5, 3)) * 255).astype(np.uint8)
    scene = Scene(FrameStack(raw, torch.float32, 1 / 255))
    gains = torch.tensor([[2.0, 1.0, 0.5], [1.0, 1.0, 1.0]])
    out = exposure_corrected(scene, gains)
    torch.testing.assert_close(out.images[0], (scene.images[0] / gains[0]).clamp(0, 1))
    torch.testing.assert_close(out.images[1, ::2, ::2], scene.images[1, ::2, ::2])
    torch.testing.assert_close(out.images[np.int64(0)], out.images[0])
    with pytest.raises(TypeError, match="one frame at a time"):
        out.images[:]


def test_clipped_pixels_do_not_bias_the_closed_form_gain():
    g = torch.Generator().manual_seed(5)
    rgb = torch.rand(32, 32, 3, generator=g)
    planted = torch.tensor([1.8, 1.6, 1.2])
    target = (rgb * planted).clamp(max=1.0)  # the camera clips: a third of the pixels are white
    assert (target >= 1.0).float().mean() > 0.2
    naive = (rgb * target).sum((0, 1)) / (rgb * rgb).sum((0, 1))
    assert (naive - planted).abs().max() > 0.2  # least squares over every pixel is biased low
    comp = ExposureGain(2, momentum=0.0, train_ids=[0]).train()
    comp(rgb, 0, target)
    torch.testing.assert_close(comp.log_gain[0].exp(), planted, atol=1e-4, rtol=0)


def test_the_loss_sees_no_error_where_the_camera_clipped():
    rgb = torch.rand(16, 16, 3, generator=torch.Generator().manual_seed(6))
    planted = torch.tensor([1.8, 1.6, 1.2])
    target = (rgb * planted).clamp(max=1.0)
    comp = ExposureGain(2, momentum=1.0, train_ids=[0, 1], prior="views").train()
    comp.set_prior(torch.stack([planted.log(), -planted.log()]), [0, 1])  # centred: gain(0) = planted
    out = comp(rgb, 0, target)
    torch.testing.assert_close(out, target, atol=1e-6, rtol=0)
    # Where the image is not clipped, brighter than the image is still an error.
    dim = target * 0.5
    assert (comp(rgb, 0, dim) - dim).abs().max() > 0.3


def test_views_prior_starts_the_gains_and_momentum_one_keeps_them():
    comp = ExposureGain(3, momentum=1.0, train_ids=[0, 1], prior="views").train()
    prior = torch.tensor([[0.2, 0.1, 0.0], [-0.2, -0.1, 0.0]])
    comp.set_prior(prior, [0, 1])
    rgb = torch.rand(8, 8, 3)
    comp(rgb, 0, rgb * 3.0)  # a visit that disagrees with the prior: ignored at momentum 1
    torch.testing.assert_close(comp.gain(0), prior[0].exp())
    torch.testing.assert_close(comp.gain(2), torch.ones(3))  # held-out image: identity
    with pytest.raises(ValueError, match="appearance.prior"):
        ExposureGain(3, prior="learned")
    with pytest.raises(ValueError, match="momentum=1"):
        ExposureGain(3, momentum=1.0)


def test_gain_model_touches_only_the_training_rgb(exposed):
    # One training step's criterion sees the render's labels unchanged and only its RGB scaled;
    # a held-out render does not go through the exposure model at all.
    cfg, scene, _ = exposed
    module = build_module(cfg, scene)
    from psplat.data.views import scene_view

    class Idle:  # stands in for the optimisers and Lightning's hooks: the step itself is real
        optimizer = property(lambda self: self)
        step = zero_grad = lambda self, *a, **k: None

    seen = {}
    module.compute_losses = lambda maps, view: (seen.update(maps) or (maps["rgb"].sum(), {}))
    module.optimizers = lambda: [Idle()]
    module.manual_backward = lambda loss: None
    module._schedulers = lambda: []
    module.densifier = None
    module.log = module.log_dict = lambda *a, **k: None
    i = scene.train_ids[0]
    view = scene_view(scene, i)
    module.train()
    module.training_step(view, 0)
    with torch.no_grad():
        plain = module.render(view)
    gain = module.appearance.gain(i)
    assert (gain - 1).abs().max() > 0.02  # this frame has a real gain
    expected = plain["rgb"] * gain
    clipped = (view["image"] >= ExposureGain.SATURATED) & (expected > 1)
    expected = torch.where(clipped, expected.clamp(max=1.0), expected)
    torch.testing.assert_close(seen["rgb"].detach(), expected, atol=1e-5, rtol=0)
    for key in plain:
        if key not in ("rgb", "projection") and torch.is_tensor(plain[key]):
            torch.testing.assert_close(seen[key].detach(), plain[key], rtol=0, atol=1e-5)
    module.eval()
    test_view = scene_view(scene, scene.test_ids[0])
    before = module.render(test_view)["rgb"].detach()
    with torch.no_grad():
        module.appearance.log_gain.add_(0.5)
    torch.testing.assert_close(module.render(test_view)["rgb"].detach(), before, rtol=0, atol=0)


def test_views_prior_without_depth_leaves_the_gains_to_their_first_visit():
    from types import SimpleNamespace

    scene = SimpleNamespace(has_depth=False)
    comp = ExposureGain(3, train_ids=[0, 1], prior="views")
    assert comp.prepare(scene) is scene
    assert not comp.seen.any()
