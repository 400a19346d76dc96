"""Issue 9 rows that need `psplat.train.job.train`: divergence, config values, resume checkpoints, the
run folder (unwritable, disk full while saving, stale results) and scene-vs-head checks.

Each builds the tiny scene in tmp_path; most fail before the first training step.  Three short
training runs in all: two diverging ones (stopped at step 1) and one 4-step run whose second
checkpoint save hits a full disk (its first checkpoint then serves the resume tests).
"""

from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from psplat.data.checks import SceneFormatError
from psplat.data.scene_writer import write_label
from psplat.train import checkpoints, config_checks, divergence, run_dir
from psplat.train.job import train
from tests.reliability.scenes import CLASSES, N_FRAMES, build_scene

CONF = Path(__file__).resolve().parents[2] / "conf"


def _cfg(root: Path, run: Path, *overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=[
            "data=scannet", f"data.root={root}", "data.image_size=null", "data.init.max_points=1500",
            f"output_dir={run}", "logger=none", "trainer.progress_bar=false", "trainer.num_threads=1",
            "trainer.max_steps=4", "trainer.val_every=4", "trainer.checkpoint_every=2",
            "head.num_queries=4", "base.densify.enabled=false", *overrides])


@pytest.fixture(scope="module")
def shared_scene(tmp_path_factory):
    return build_scene(tmp_path_factory.mktemp("reliability") / "scene")


# -------------------------------------------------------------------------------- divergence

@pytest.mark.parametrize("override, key", [("base.params.lr_means=1e6", "base.params.lr_means"),
                                           ("loss.weights.rgb=1e39", "loss.weights.rgb")])
def test_divergence_stops_at_once_naming_step_terms_and_keys(tmp_path, shared_scene, override, key):
    run = tmp_path / "run"
    # A previous run's results in the same folder must not survive as if they were this run's.
    (run / "predictions").mkdir(parents=True)
    (run / "metrics.json").write_text(json.dumps({"test/pq": 1.0}))
    cfg = _cfg(shared_scene, run, override, "trainer.max_steps=100", "trainer.checkpoint_every=1")
    with pytest.raises(divergence.DivergenceError) as err:
        train(cfg)
    msg = str(err.value)
    assert "diverged at step 1" in msg and key in msg
    if "rgb" in key:
        assert "non-finite" in msg
    assert not (run / "metrics.json").exists() and not (run / "predictions").exists()
    # Checkpointing runs after the guard: no checkpoint of the diverged parameters was written.
    assert not (run / "checkpoints" / "last.ckpt").exists()


# -------------------------------------------------------------------------------- config values

@pytest.mark.parametrize("override, key", [
    ("base.params.lr_means=-1.6e-4", "base.params.lr_means"),
    ("base.params.lr_colors=0", "base.params.lr_colors"),
    ("head.semantic_lr=-1e-3", "head.semantic_lr"),
    ("head.temperature=0", "head.temperature"),
    ("head.num_queries=0", "head.num_queries"),
    ("head.num_queries=-1", "head.num_queries"),
    ("base.params.lr_means=abc", "base.params.lr_means"),
    ("trainer.max_steps=-1", "trainer.max_steps"),
    ("trainer.num_threads=-2", "trainer.num_threads"),
    ("loss.weights.sem=-1", "loss.weights.sem"),
])
def test_bad_config_value_is_refused_at_start_naming_the_key(tmp_path, override, key):
    # data.root does not even exist: validation must come before anything is read.
    cfg = _cfg(tmp_path / "nowhere", tmp_path / "run", override)
    with pytest.raises(config_checks.ConfigError) as err:
        train(cfg)
    assert str(err.value).startswith(key + "=")


def test_num_queries_auto_is_accepted(tmp_path):
    config_checks.validate_config(_cfg(tmp_path, tmp_path / "run", "head.num_queries=auto"))


# -------------------------------------------------------------------------------- checkpoints and disk

@pytest.fixture(scope="module")
def disk_full_run(tmp_path_factory, shared_scene):
    """4 steps, a checkpoint every 2; the second save fails half-written with ENOSPC."""
    run = tmp_path_factory.mktemp("diskfull") / "run"
    real_save, calls = torch.save, []

    def save_until_disk_full(obj, f, *a, **k):
        calls.append(1)
        if len(calls) < 2:
            return real_save(obj, f, *a, **k)
        f.write(b"PK\x03\x04 half a checkpoint")
        raise OSError(errno.ENOSPC, "No space left on device")

    mp = pytest.MonkeyPatch()
    mp.setattr(checkpoints.torch, "save", save_until_disk_full)
    try:
        with pytest.raises(OSError) as err:
            train(_cfg(shared_scene, run))
    finally:
        mp.undo()
    return run, str(err.value)


def test_disk_full_while_saving_names_the_file_and_keeps_the_last_checkpoint(disk_full_run):
    run, msg = disk_full_run
    last = run / "checkpoints" / "last.ckpt"
    assert str(last) in msg and "kept intact" in msg
    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    assert ckpt["global_step"] == 2  # the first save, untouched by the failed second one
    assert [p.name for p in last.parent.iterdir()] == ["last.ckpt"]  # no temporary left behind
    assert not (run / "metrics.json").exists()


@pytest.mark.parametrize("damage", ["truncated", "empty", "random_bytes", "folder"])
def test_unreadable_resume_checkpoint_names_the_file(tmp_path, shared_scene, disk_full_run, damage):
    good = disk_full_run[0] / "checkpoints" / "last.ckpt"
    bad = tmp_path / "bad.ckpt"
    if damage == "truncated":
        bad.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    elif damage == "empty":
        bad.write_bytes(b"")
    elif damage == "random_bytes":
        bad.write_bytes(np.random.default_rng(0).bytes(4096))
    else:
        bad.mkdir()
    with pytest.raises(checkpoints.CheckpointError) as err:
        train(_cfg(shared_scene, tmp_path / "run", f"resume={bad}"))
    msg = str(err.value)
    assert f"resume={bad}" in msg and "weights_only=False" not in msg


def test_checkpoint_of_another_config_says_which_setting_differs(tmp_path, shared_scene, disk_full_run):
    good = disk_full_run[0] / "checkpoints" / "last.ckpt"
    with pytest.raises(checkpoints.CheckpointError) as err:
        train(_cfg(shared_scene, tmp_path / "run", f"resume={good}", "head.num_queries=6"))
    msg = str(err.value)
    assert "not a checkpoint of this configuration" in msg and "head.num_queries: checkpoint 4, this run 6" in msg


def test_resume_accepts_a_new_loss_weight_and_refuses_a_learning_rate_change(shared_scene, tmp_path,
                                                                           disk_full_run):
    from psplat.train.job import build_module, load_scene_from_config

    good = disk_full_run[0] / "checkpoints" / "last.ckpt"
    cfg = _cfg(shared_scene, tmp_path / "run", f"resume={good}", "loss.weights.sem=0.5")
    scene = load_scene_from_config(cfg)
    module = build_module(cfg, scene)
    checkpoints.check_resume(cfg, module)  # no error: the tensors fit, a loss weight applies on resume
    # Lightning would restore the optimizer's old rate: a changed lr is refused, not ignored.
    cfg = _cfg(shared_scene, tmp_path / "run", f"resume={good}", "base.params.lr_colors=1e-4")
    with pytest.raises(checkpoints.CheckpointError, match=r"base\.params\.lr_colors: checkpoint 0\.01, this run 0\.0001"):
        checkpoints.check_resume(cfg, module)


def test_unwritable_run_folder_names_the_path(tmp_path, shared_scene):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    run = blocker / "run"  # cannot be created under a file (chmod is no obstacle for root)
    with pytest.raises(PermissionError) as err:
        train(_cfg(shared_scene, run))
    assert str(run) in str(err.value)
    if os.geteuid() != 0:
        ro = tmp_path / "read_only"
        ro.mkdir()
        ro.chmod(0o555)
        with pytest.raises(PermissionError, match=str(ro)):
            run_dir.prepare_run_dir(ro)


# -------------------------------------------------------------------------------- scene vs heads

def test_class_table_without_thing_class_is_an_error_before_training(tmp_path):
    table = CLASSES.to_json()
    for c in table:
        c["thing"] = False
    root = build_scene(tmp_path / "scene")
    (root / "classes.json").write_text(json.dumps(table))
    with pytest.raises(SceneFormatError) as err:
        train(_cfg(root, tmp_path / "run"))
    assert str(root / "classes.json") in str(err.value) and "thing" in str(err.value)


def test_all_void_scene_is_an_error_before_training(tmp_path):
    root = build_scene(tmp_path / "scene")
    shutil.rmtree(root / "gt_semantic")
    shutil.rmtree(root / "gt_instance")
    for i in range(N_FRAMES):
        write_label(root / "pseudo_semantic" / f"{i}.png", np.zeros((48, 64), np.int64))
    with pytest.raises(SceneFormatError) as err:
        train(_cfg(root, tmp_path / "run"))
    assert str(root / "pseudo_semantic") in str(err.value) and "void" in str(err.value)


def test_scene_without_thing_pixels_warns_that_the_instance_head_learns_nothing(tmp_path, caplog):
    from psplat.data.scene_reader import load_scene

    root = build_scene(tmp_path / "scene")
    for i in range(N_FRAMES):
        write_label(root / "pseudo_semantic" / f"{i}.png", np.ones((48, 64), np.int64))  # wall only
    scene = load_scene(root)
    with caplog.at_level("WARNING", logger="psplat"):
        config_checks.check_scene(_cfg(root, tmp_path / "run"), scene)
    assert "no training pixel has a thing class" in caplog.text and str(root / "pseudo_semantic") in caplog.text


def test_unwritable_hydra_run_folder_is_named_before_hydra_opens_its_log(tmp_path):
    from omegaconf import OmegaConf

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    cfg = OmegaConf.create({"hydra": {"run": {"dir": str(blocker / "run")}, "sweep": {"dir": str(tmp_path / "ok")}}})
    with pytest.raises(SystemExit, match=f"hydra.run.dir={blocker / 'run'}"):
        run_dir.RunDirCheck().on_run_start(config=cfg)
    run_dir.RunDirCheck().on_multirun_start(config=cfg)  # a creatable folder passes
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):  # registered in conf/train.yaml
        hc = compose(config_name="train", return_hydra_config=True).hydra.callbacks
    assert any(c._target_ == "psplat.train.run_dir.RunDirCheck" for c in hc.values())


def test_a_native_crash_prints_the_python_stack():
    """run_dir.enable_crash_traces (called by train): a segfault names the Python frames."""
    import subprocess
    import sys

    code = ("from psplat.train import run_dir\n"
            "def kernel_step():\n"
            "    import faulthandler; faulthandler._sigsegv()\n"
            "run_dir.enable_crash_traces(); kernel_step()\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode != 0
    assert "Segmentation fault" in out.stderr and "kernel_step" in out.stderr
