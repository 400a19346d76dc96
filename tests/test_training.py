"""End-to-end: a tiny training run on a tiny synthetic scene, its outputs, resume, and the
guard that the training loop never reads ground-truth labels."""

import json
from pathlib import Path

import cv2
import lightning as L
import pytest
from hydra import compose, initialize_config_dir

from psplat.core.ply import read_gaussian_ply
from psplat.train.job import train

CONF = Path(__file__).resolve().parents[1] / "conf"
TINY = ["data.synthetic.width=48", "data.synthetic.height=36", "data.synthetic.num_frames=15"]


def _cfg(tmp_path, *overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=[
            "experiment=fast", *TINY, f"data.cache_dir={tmp_path.parent / 'scene_cache'}", f"output_dir={tmp_path / 'run'}",
            "logger=csv", "trainer.progress_bar=false", "data.init.max_points=3000",
            "trainer.max_steps=12", "trainer.val_every=6", "trainer.checkpoint_every=6",
            "base.densify.refine_start_iter=2", "base.densify.refine_every=4", *overrides])


@pytest.fixture()
def gt_reads(monkeypatch):
    """Records every ground-truth label file opened, and whether trainer.fit was running."""
    reads, phase = [], {"fit": False}
    real_imread, real_fit = cv2.imread, L.Trainer.fit

    def spy_imread(path, *a, **k):
        if "gt_semantic" in str(path) or "gt_instance" in str(path):
            reads.append((str(path), phase["fit"]))
        return real_imread(path, *a, **k)

    def spy_fit(self, *a, **k):
        phase["fit"] = True
        try:
            return real_fit(self, *a, **k)
        finally:
            phase["fit"] = False

    monkeypatch.setattr(cv2, "imread", spy_imread)
    monkeypatch.setattr(L.Trainer, "fit", spy_fit)
    return reads


def test_panoptic_training_run_writes_everything_and_never_reads_gt_while_training(tmp_path, gt_reads):
    cfg = _cfg(tmp_path, "head=panoptic")
    metrics = train(cfg)
    run = tmp_path / "run"
    saved = json.loads((run / "metrics.json").read_text())
    for key in ["test/psnr", "test/ssim", "train/wall_s", "gaussians/count", "test/pq", "test/sq",
                "test/rq", "test/miou", "test/macc", "test/mcov", "test/mwcov", "pseudo/pq", "pseudo/miou"]:
        assert key in saved and saved[key] == pytest.approx(metrics[key])
    assert saved["train/steps"] == 12
    ply = read_gaussian_ply(run / "point_cloud.ply")
    assert len(ply["x"]) == saved["gaussians/count"]
    assert {"semantic_class", "instance_query", "f_dc_0", "opacity", "rot_3"} <= set(ply)
    assert len(list((run / "renders").glob("*.png"))) == 3  # 15 frames, every 5th held out
    assert len(list((run / "predictions" / "pred_instance").glob("*.png"))) == 3
    # Ground truth was read (by the evaluator) but never while trainer.fit ran.
    assert gt_reads and not any(during_fit for _, during_fit in gt_reads)


def test_resume_from_checkpoint_continues_with_the_densified_store(tmp_path):
    first = train(_cfg(tmp_path, "trainer.max_steps=8", "trainer.checkpoint_every=8"))
    ckpt = tmp_path / "run" / "checkpoints" / "last.ckpt"
    assert ckpt.is_file()
    resumed = train(_cfg(tmp_path, "trainer.max_steps=10", f"resume={ckpt}",
                         "output_dir=" + str(tmp_path / "run2")))
    assert first["train/steps"] == 8 and resumed["train/steps"] == 10
    import torch

    state = torch.load(tmp_path / "run2" / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    # the resumed store is the densified one, row for row
    assert state["state_dict"]["store.params.means"].shape[0] == resumed["gaussians/count"]
    # the means' LR schedule (Lightning's scheduler) resumed too: lr = lr0 * ratio^(step / max_steps)
    (sched,) = state["lr_schedulers"]
    assert sched["last_epoch"] == 10
    assert sched["_last_lr"][0] == pytest.approx(sched["base_lrs"][0] * 0.01 ** (10 / 10), rel=1e-9)


def test_gsplat_without_cuda_is_a_clear_error(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("CUDA present")
    with pytest.raises(RuntimeError, match="rasterizer=torch"):
        train(_cfg(tmp_path, "rasterizer=gsplat"))


@pytest.mark.parametrize("overrides", [["base=surfel", "loss.weights.warp=1.0"], ["head.blend=feature"], ["head.attention=global"],
                                       ["loss.weights.warp=1.0"], ["base=surfel"], ["base=2dgs"],
                                       ["base=surfel", "base.params.init=planar"],
                                       ["head.query_init=masks", "head.num_queries=4"]])
def test_head_and_loss_variants_train_and_evaluate(tmp_path, overrides):
    metrics = train(_cfg(tmp_path, "head=panoptic", "trainer.max_steps=4", "trainer.val_every=4",
                         *overrides))
    import math

    from psplat.eval import METRIC_KEYS

    assert all(math.isfinite(metrics[f"test/{k}"]) for k in METRIC_KEYS)
    assert metrics["train/steps"] == 4
    # pseudo/ is the pseudo masks of the held-out frames, whatever the method: scored here directly
    assert {k: metrics[f"pseudo/{k}"] for k in METRIC_KEYS} == pytest.approx(_pseudo_scores(tmp_path))


def _pseudo_scores(tmp_path) -> dict:
    import torch

    from psplat.data import load_ground_truth, load_scene
    from psplat.eval import evaluate_panoptic

    root = next((tmp_path.parent / "scene_cache").iterdir())
    scene = load_scene(root)
    ids = scene.test_ids
    gs, gi = load_ground_truth(root, [scene.frame_names[i] for i in ids])
    sem, ins = scene.pseudo_semantic[ids], scene.pseudo_instance[ids].clone()
    for f in range(len(ids)):  # per-frame ids made unique by hand, stuff pixels get instance 0
        ins[f] = torch.where(ins[f] > 0, ins[f] + f * 1000, ins[f])
    ins = torch.where(torch.isin(sem, torch.as_tensor(scene.classes.thing_ids)), ins, torch.zeros_like(ins))
    return evaluate_panoptic(sem, ins, gs, gi, scene.classes)


def test_query_sigma_bound_holds_through_training(tmp_path):
    import torch

    def max_sigma_and_bound(run_name, ratio):
        train(_cfg(tmp_path, "head.query_lr=0.2", f"head.query_max_sigma_ratio={ratio}",
                   f"output_dir={tmp_path / run_name}"))
        sd = torch.load(tmp_path / run_name / "checkpoints" / "last.ckpt", map_location="cpu",
                        weights_only=False)["state_dict"]
        return (float(sd["heads.instance.queries.log_scales"].max()),
                float(sd["heads.instance.queries.max_log_scale"]))

    bounded, bound = max_sigma_and_bound("bounded", 1.0)
    free, no_bound = max_sigma_and_bound("free", "null")
    assert no_bound == float("inf")
    assert free > bound + 1e-3  # the queries do want to grow here...
    assert bounded <= bound + 1e-6  # ...and the bound stops them
