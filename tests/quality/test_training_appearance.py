"""SH colour and exposure compensation inside a real (tiny) training run."""

from __future__ import annotations

from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from psplat.train.job import build_module, load_scene_from_config, train

CONF = Path(__file__).resolve().parents[2] / "conf"


def _cfg(tmp_path, *overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=[
            "experiment=fast", "data.synthetic.width=32", "data.synthetic.height=24",
            "data.synthetic.num_frames=10", "data.synthetic.specular=1.0", "data.synthetic.exposure_std=0.3",
            f"data.cache_dir={tmp_path.parent / 'scene_cache'}", f"output_dir={tmp_path / 'run'}",
            "logger=none", "trainer.progress_bar=false", "data.init.max_points=600",
            "trainer.max_steps=8", "trainer.val_every=8", "trainer.checkpoint_every=8",
            "base.densify.refine_start_iter=2", "base.densify.refine_every=4",
            "appearance=affine", "base.params.sh_degree=1", *overrides])


def test_sh_and_exposure_train_on_training_images_only(tmp_path):
    cfg = _cfg(tmp_path)
    metrics = train(cfg)
    assert metrics["train/steps"] == 8
    state = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=False)["state_dict"]
    delta = state["appearance.delta"]  # [frames, 3, 4]
    scene = load_scene_from_config(cfg)
    assert delta.shape[0] == scene.num_frames
    moved = delta.flatten(1).abs().amax(1) > 0
    assert moved[scene.train_ids].any()
    assert not moved[scene.test_ids].any()  # held-out images never get a transform
    rest = state["store.params.sh_rest"]
    assert rest.shape[1:] == (3, 3) and rest.abs().max() > 0  # the SH bands learned something


def test_exposure_compensation_never_reaches_rendering(tmp_path):
    cfg = _cfg(tmp_path)
    scene = load_scene_from_config(cfg)
    module = build_module(cfg, scene)
    from psplat.data.views import scene_view

    view = scene_view(scene, scene.train_ids[0])
    before = module.render(view)["rgb"].detach()
    with torch.no_grad():
        module.appearance.delta.normal_(0, 0.2)
    torch.testing.assert_close(module.render(view)["rgb"].detach(), before, rtol=0, atol=0)
