"""A tiny training run logged to W&B in offline mode leaves the logged keys and panels on disk."""

from pathlib import Path

from hydra import compose, initialize_config_dir

from psplat.train.job import train

CONF = Path(__file__).resolve().parents[1] / "conf"


def test_offline_wandb_run_holds_logged_keys(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_SILENT", "true")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[
            "data.synthetic.width=48", "data.synthetic.height=36", "data.synthetic.num_frames=15",
            f"data.cache_dir={tmp_path.parent / 'scene_cache'}", f"output_dir={tmp_path / 'run'}",
            "logger=wandb", "logger.group=unit-test", "head=panoptic", "loss.weights.warp=1.0",
            "trainer.progress_bar=false", "trainer.max_steps=4", "trainer.val_every=2",
            "trainer.log_every=1", "data.init.max_points=2000"])
    train(cfg)
    # wandb-core writes the run file in its own process; teardown waits until it has (after
    # other tests in the same process, finish() alone returned before the file was written)
    import wandb

    wandb.teardown()
    runs = list((tmp_path / "run" / "wandb").glob("offline-run-*"))
    assert len(runs) == 1
    record = next(runs[0].glob("run-*.wandb")).read_bytes()
    for key in ["train/loss", "train/rgb", "train/sem", "train/ins_dice", "train/warp", "val/psnr",
                "test/pq", "pseudo/pq", "test/miou", "gaussians/count", "unit-test"]:
        assert key.encode() in record, key
    media = runs[0] / "files" / "media"
    assert list((media / "images" / "val").glob("panel_*.png"))
    assert list((media / "images" / "test").glob("panel_*.png"))  # final panels with ground truth
    assert list((media / "table" / "test").glob("summary_*.table.json"))
