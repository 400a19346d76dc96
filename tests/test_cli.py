"""The `psplat` command: its help, its dispatch to the tools' main(argv), and `psplat train`
composing the packaged config tree from any folder, with a user's --config-dir beside it."""

import inspect
import importlib
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from psplat import cli

REPO = Path(__file__).resolve().parents[1]
TINY = ["data.synthetic.num_frames=15", "data.synthetic.width=48", "data.synthetic.height=36",
        "data.init.max_points=2000", "trainer.max_steps=4", "trainer.val_every=4", "trainer.checkpoint_every=4",
        "trainer.num_threads=1", "trainer.progress_bar=false"]


def psplat(*args: str, cwd: Path, env: dict | None = None, timeout: int = 600) -> subprocess.CompletedProcess:
    """`psplat ...` as the console script runs it (python -m psplat.cli: the same main)."""
    return subprocess.run([sys.executable, "-m", "psplat.cli", *args], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=timeout)


def test_console_script_is_declared():
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["psplat"] == "psplat.cli:main"
    assert scripts["psplat-eval"] == "psplat.eval.cli:main"


def test_help_lists_every_command_on_one_line(tmp_path):
    out = psplat("--help", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    for name in ["train", "view", "edit", "export", "render", "masks", "convert", "eval", "report"]:
        rows = [ln for ln in lines if ln.split()[:1] == [name]]
        assert len(rows) == 1 and len(rows[0].split()) > 2, name  # the name and a description


def test_unknown_command_is_a_usage_error(capsys):
    assert cli.main(["trian"]) == 2
    err = capsys.readouterr().err
    assert "unknown command 'trian'" in err and "train" in err


@pytest.mark.parametrize("name", list(cli.TOOLS))
def test_every_tool_command_has_a_main_taking_argv(name):
    main = importlib.import_module(cli.TOOLS[name][0]).main
    assert list(inspect.signature(main).parameters)[:1] == ["argv"]


def test_a_tool_gets_the_remaining_arguments(tmp_path, capsys):
    """psplat eval DIR runs psplat-eval's main with [DIR]: its own error for a missing folder."""
    status = cli.main(["eval", str(tmp_path / "missing")])
    assert status == 2
    assert str(tmp_path / "missing") in capsys.readouterr().err


def test_train_composes_the_packaged_config_from_any_folder(tmp_path):
    out = psplat("train", "--cfg", "job", "data=scannet", "data.root=/somewhere", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "root: /somewhere" in out.stdout and "name: scannet" in out.stdout
    assert not any(tmp_path.iterdir())  # printing the config writes nothing


def test_config_dir_adds_the_users_groups(tmp_path):
    mine = tmp_path / "my_conf"
    (mine / "data").mkdir(parents=True)
    (mine / "data" / "myroom.yaml").write_text("defaults:\n  - synthetic\n  - _self_\nsynthetic:\n  seed: 17\n")
    # flags between overrides: the job-name override psplat adds must not split them (argparse)
    out = psplat("train", "seed=3", "--config-dir", str(mine), "data=myroom", "--cfg", "job", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "seed: 17" in out.stdout and "name: synthetic" in out.stdout and "seed: 3" in out.stdout


def test_train_py_and_psplat_train_print_the_same_config(tmp_path):
    args = ["--cfg", "job", "base=2dgs", "trainer=fast"]
    a = subprocess.run([sys.executable, str(REPO / "train.py"), *args], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    b = psplat("train", *args, cwd=tmp_path)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    assert a.stdout == b.stdout and "max_steps: 500" in a.stdout


@pytest.mark.slow
def test_psplat_train_runs_from_an_empty_folder(tmp_path):
    """A whole (tiny) run from an empty folder: Hydra's run folder under it, train.log, metrics."""
    cache = tmp_path / "cache"
    work = tmp_path / "work"
    work.mkdir()
    out = psplat("train", "trainer=fast", "logger=none", *TINY, f"data.cache_dir={cache}", cwd=work)
    assert out.returncode == 0, out.stderr[-3000:]
    runs = list((work / "outputs").glob("*/*"))
    assert len(runs) == 1
    assert (runs[0] / "train.log").is_file() and (runs[0] / "metrics.json").is_file()
    assert (runs[0] / "point_cloud.ply").is_file()
    assert "Traceback" not in out.stderr
