"""Errors a person can act on: each family (bad scene, bad config value, unwritable output,
missing extra, missing input file) prints one short block on stderr naming the file or key,
exits with status 2 and shows no traceback; --debug / HYDRA_FULL_ERROR=1 bring the traceback back.
Run as the console script runs (a subprocess of psplat.cli), from an empty folder."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra.errors import MissingConfigException

from psplat import cli
from psplat.errors import MissingExtraError, require_module

MAX_LINES = 6
TINY = ["data.synthetic.num_frames=15", "data.synthetic.width=48", "data.synthetic.height=36",
        "data.init.max_points=2000", "trainer.max_steps=2", "trainer.num_threads=1", "trainer.progress_bar=false"]


def run_cli(argv: list[str], cwd: Path, block: tuple[str, ...] = (), env: dict | None = None):
    """psplat.cli.main(argv) in a fresh interpreter; `block`: modules made unimportable first
    (sys.modules[name] = None, what an uninstalled extra looks like to an import)."""
    code = ("import sys\n" + "".join(f"sys.modules[{m!r}] = None\n" for m in block)
            + "from psplat.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    environ = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.run([sys.executable, "-c", code, *argv], cwd=cwd, capture_output=True, text=True,
                          env={**environ, **(env or {})}, timeout=600)


def assert_short_error(out, *names: str) -> None:
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, out.stderr[-3000:]
    assert "Traceback" not in out.stderr
    # the block: from its "error:" line to the end (progress bars of the steps before may precede it)
    start = next(i for i, ln in enumerate(lines) if ": error: " in ln)
    assert len(lines) - start <= MAX_LINES, out.stderr
    for name in names:
        assert name in out.stderr, (name, out.stderr)


def test_missing_scene_folder(tmp_path):
    out = run_cli(["train", "data=scannet", "data.root=/nonexistent", "logger=none"], tmp_path)
    assert_short_error(out, "data.root=/nonexistent", "does not exist")


def test_bad_scene_content(tmp_path):
    (tmp_path / "scene").mkdir()
    (tmp_path / "scene" / "notes.txt").write_text("not a scene")
    out = run_cli(["train", "data=scannet", f"data.root={tmp_path / 'scene'}", "logger=none"], tmp_path)
    # a SceneFormatError / FileNotFoundError of the reader, naming the file it wanted
    assert_short_error(out, str(tmp_path / "scene"))


def test_bad_config_value(tmp_path):
    out = run_cli(["train", "trainer.max_steps=0", "logger=none"], tmp_path)
    assert_short_error(out, "trainer.max_steps=0", "must be >= 1")


def test_unknown_option_lists_the_options(tmp_path):
    out = run_cli(["train", "data=scanet"], tmp_path)
    assert_short_error(out, "data/scanet", "scannet | scannetpp")


def test_unknown_key(tmp_path):
    out = run_cli(["train", "trainer.max_step=10"], tmp_path)
    assert_short_error(out, "trainer.max_step")


def test_unwritable_output_dir(tmp_path):
    (tmp_path / "a_file").write_text("")
    target = tmp_path / "a_file" / "run"  # under a file: not writable, even for root
    out = run_cli(["train", f"output_dir={target}", "logger=none"], tmp_path)
    assert_short_error(out, str(target), "output_dir")


def test_unwritable_hydra_run_dir(tmp_path):
    (tmp_path / "a_file").write_text("")
    out = run_cli(["train", f"hydra.run.dir={tmp_path / 'a_file' / 'run'}", "logger=none"], tmp_path)
    assert_short_error(out, "hydra.run.dir=")


def test_missing_extra_names_the_pip_install(tmp_path):
    out = run_cli(["train", "logger=tensorboard", *TINY, f"data.cache_dir={tmp_path / 'cache'}",
                   f"output_dir={tmp_path / 'run'}"], tmp_path, block=("tensorboard", "tensorboardX"))
    assert_short_error(out, "logger=tensorboard", "pip install 'psplat[tensorboard]'")


def test_missing_weights(tmp_path):
    import cv2
    import numpy as np

    (tmp_path / "scene" / "color").mkdir(parents=True)
    cv2.imwrite(str(tmp_path / "scene" / "color" / "0.png"), np.zeros((24, 32, 3), np.uint8))
    out = run_cli(["masks", str(tmp_path / "scene"), "segmenter=mask2former", f"model_path={tmp_path / 'none'}"],
                  tmp_path)
    assert_short_error(out, f"segmenter.model.path={tmp_path / 'none'}", "hf download")


def test_tool_errors_are_short_too(tmp_path):
    out = run_cli(["render", str(tmp_path / "no_run")], tmp_path)
    assert_short_error(out, str(tmp_path / "no_run"))


def test_debug_and_hydra_full_error_show_the_traceback(tmp_path):
    for argv, env in ((["--debug", "train", "data=scannet", "data.root=/nonexistent", "logger=none"], None),
                      (["train", "data=scannet", "data.root=/nonexistent", "logger=none"], {"HYDRA_FULL_ERROR": "1"})):
        out = run_cli(argv, tmp_path, env=env)
        assert out.returncode == 1 and "Traceback" in out.stderr and "data.root=/nonexistent" in out.stderr


# ----------------------------------------------------------------------------- the block itself

def test_a_bug_is_not_reported_as_a_user_error():
    assert cli.error_family(RuntimeError("index out of range")) is None
    assert cli.error_family(ImportError("cannot import name 'x' from 'psplat.core'", name="psplat.core")) is None
    assert cli.report(KeyError("x"), "psplat") is None


def test_families_of_the_raised_types():
    from psplat.data.checks import SceneFormatError
    from psplat.masks.models import MissingWeightsError
    from psplat.train.checkpoints import CheckpointError
    from psplat.train.config_checks import ConfigError

    assert cli.error_family(SceneFormatError("a")) == "scene"
    assert cli.error_family(ConfigError("a")) == "config"
    assert cli.error_family(CheckpointError("a")) == "checkpoint"
    assert cli.error_family(MissingWeightsError("a")) == "weights"
    assert cli.error_family(PermissionError("a")) == "output"
    assert cli.error_family(FileNotFoundError("a")) == "file"
    assert cli.error_family(ModuleNotFoundError("No module named 'pycolmap'", name="pycolmap")) == "extra"


def test_missing_extra_error_says_which_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboard", None)
    with pytest.raises(MissingExtraError) as e:
        require_module("tensorboard", "logger=tensorboard")
    text = cli.format_error(e.value, cli.error_family(e.value), "psplat train")
    assert "pip install 'psplat[tensorboard]'" in text and "logger=tensorboard" in text


def test_long_hydra_option_lists_stay_short():
    options = "\n".join(f"\t{n}" for n in [f"option_{i}" for i in range(40)])
    exc = MissingConfigException(f"In 'train': Could not find 'data/x'\n\nAvailable options in 'data':\n{options}\n"
                                 "Config search path:\n\tprovider=hydra, path=pkg://hydra.conf\n", missing_cfg_file="x")
    text = cli.format_error(exc, "config", "psplat train")
    assert len(text.splitlines()) <= MAX_LINES and "option_39" in text and "provider" not in text
