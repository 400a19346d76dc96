"""Every command the README shows runs.

The commands are read out of README.md itself: every line of its fenced ```bash blocks (joined
at trailing backslashes, comments dropped, split at `&&`) and every inline code span of its
prose that starts with `python ` or `pip `. Each one is handled by exactly one rule below; a
command no rule knows fails the test, so a new README command needs a rule here.

Executed, on a tiny run trained once for this module (64 x 48 views, 200 steps, ~15 s; the
README's `outputs/<run>` is that run folder, and paths the README writes under `outputs/` or
`docs/` are sent to a temporary folder):
    python -m psplat.tools.edit / export_objects / render / eval.cli   (in this process, as `-m`)
    python docs/readme_picture.py                                      (in this process)
    python -m psplat.tools.view   (a subprocess on a free port instead of 8080: it must answer
                                   HTTP, then it is stopped; skipped without the viewer extra)

Composed only, because running them takes minutes, a network or model weights:
    python train.py ...        the overrides compose with Hydra against conf/train.yaml and
                               train.py exists (training is minutes to hours)
    python -m psplat.masks ... its overrides compose against conf/masks (the segmenters need
                               Hugging Face weights, never downloaded)
    pip install ...            every extra named exists in pyproject.toml and the torch pin
                               satisfies its requirement (installing needs the network)
    python3 -m venv / . .venv/bin/activate   only recognised (they make the environment)
    python -m pytest -q        it is the suite that runs this test; checked to be the exact
                               command of the Quick start and of .ci/run

Also: the README is at most 150 lines, and every relative link and image in it exists.
"""

from __future__ import annotations

import re
import runpy
import shlex
import socket
import subprocess
import sys
import time
import tomllib
import urllib.request
import warnings
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CONF = ROOT / "conf"
RUN = "outputs/<run>"  # the README's placeholder for a finished run folder


# ------------------------------------------------------------------ reading the README
def _split(line: str) -> list[list[str]]:
    """One shell line -> its commands (argv lists), split at `&&`, comments dropped."""
    words = shlex.split(line, comments=True)
    out, cur = [], []
    for w in words:
        if w == "&&":
            out.append(cur)
            cur = []
        else:
            cur.append(w)
    return [c for c in out + [cur] if c]


def readme_commands(text: str) -> list[tuple[str, list[str]]]:
    """[(section, argv)] of every fenced bash line and every inline `python ...` / `pip ...`."""
    commands, section = [], ""
    fence = re.compile(r"^```bash\n(.*?)^```", re.S | re.M)
    pos = 0
    for m in list(fence.finditer(text)) + [None]:
        prose = text[pos:m.start() if m else len(text)]
        for line in prose.splitlines():
            if line.startswith("#"):
                section = line.lstrip("# ").strip()
            for span in re.findall(r"`((?:python|pip) [^`]+)`", line):
                commands += [(section, argv) for argv in _split(span)]
        if m is None:
            break
        block = m.group(1).replace("\\\n", " ")
        for line in block.splitlines():
            commands += [(section, argv) for argv in _split(line)]
        pos = m.end()
    return commands


TEXT = README.read_text()
COMMANDS = readme_commands(TEXT)


def _quick_start_lines() -> list[str]:
    start = TEXT.index("## Quick start")
    end = TEXT.index("\n## ", start + 1)
    return [ln.strip() for ln in TEXT[start:end].splitlines()]


# ------------------------------------------------------------------ the tiny run
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    from tests.viewer.conftest import train_small_run

    base = tmp_path_factory.mktemp("readme_run")
    return train_small_run(base / "run", base / "scenes")


def _substitute(argv: list[str], run: Path, scratch: Path) -> list[str]:
    """The README's placeholders -> the tiny run; paths it would write in the repo -> scratch."""
    out = []
    for a in argv:
        if RUN in a:  # also inside key=value arguments (edit's out=outputs/<run>_no_lamp)
            a = a.replace(RUN, str(run))
        elif a.startswith("docs/") and a.endswith(".png"):
            a = str(scratch / Path(a).name)
        out.append(a)
    return out


def _run_module(module: str, args: list[str]) -> None:
    """`python -m module args` in this process; a non-zero exit fails."""
    old = sys.argv
    sys.argv = [module, *args]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # "found in sys.modules" for imported modules
            runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as e:
        assert e.code in (0, None), f"python -m {module} {' '.join(args)} exited with {e.code}"
    finally:
        sys.argv = old


def _run_script(path: Path, args: list[str]) -> None:
    old = sys.argv
    sys.argv = [str(path), *args]
    try:
        runpy.run_path(str(path), run_name="__main__")
    except SystemExit as e:
        assert e.code in (0, None), f"python {path} {' '.join(args)} exited with {e.code}"
    finally:
        sys.argv = old


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ------------------------------------------------------------------ the rules
EXECUTED_MODULES = {"psplat.tools.edit", "psplat.tools.export_objects", "psplat.tools.render",
                    "psplat.eval.cli"}


def _kind(argv: list[str]) -> str:
    if argv[:3] == ["python3", "-m", "venv"] or argv[0] == ".":
        return "setup"
    if argv[:2] == ["pip", "install"]:
        return "pip"
    if argv == ["python", "-m", "pytest", "-q"]:
        return "pytest"
    if argv[:2] == ["python", "train.py"]:
        return "train"
    if argv[:3] == ["python", "-m", "psplat.masks"]:
        return "masks"
    if argv[:3] == ["python", "-m", "psplat.tools.view"]:
        return "view"
    if argv[:2] == ["python", "-m"] and argv[2] in EXECUTED_MODULES:
        return "module"
    if argv[:2] == ["python", "docs/readme_picture.py"]:
        return "picture"
    return "unknown"


def test_every_readme_command_has_a_rule():
    assert COMMANDS, "no commands found in README.md"
    unknown = [" ".join(a) for _, a in COMMANDS if _kind(a) == "unknown"]
    assert not unknown, f"README commands with no rule in tests/test_readme.py: {unknown}"


def test_readme_is_a_front_door():
    assert len(TEXT.splitlines()) <= 150
    for target in re.findall(r"\]\(([^)#\s]+)\)", TEXT):
        if "://" not in target:
            assert (ROOT / target).exists(), f"README links to {target}, which does not exist"


def test_quick_start_has_the_ci_commands():
    """.ci/run installs as the README says and runs the README's test command."""
    lines = _quick_start_lines()
    assert "python -m pytest -q" in lines
    assert "pip install torch==2.13.0 && pip install -e '.[dev,masks,viewer,colmap]'" in lines
    ci_lines = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert "python -m pytest -q" in ci_lines
    ci = [ln.replace("pip install -q ", "pip install ") for ln in ci_lines]
    for cmd in ("pip install torch==2.13.0", "pip install -e '.[dev,masks,viewer,colmap]'"):
        assert cmd in ci, f".ci/run does not run {cmd!r} as the README says"


def test_pip_installs_name_real_extras_and_a_torch_in_range():
    from packaging.requirements import Requirement
    from packaging.version import Version

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = set(project["optional-dependencies"])
    torch_req = next(Requirement(r) for r in project["dependencies"] if Requirement(r).name == "torch")
    pips = [a for _, a in COMMANDS if _kind(a) == "pip"]
    assert pips
    for argv in pips:
        for target in argv[2:]:
            if target == "-e":
                continue
            if target.startswith("torch=="):
                assert Version(target.split("==")[1]) in torch_req.specifier, (target, str(torch_req))
                continue
            m = re.fullmatch(r"\.(?:\[([\w,-]+)\])?", target)
            assert m, f"unexpected pip target {target!r} in the README"
            named = set(m.group(1).split(",")) if m.group(1) else set()
            assert named <= extras, f"README installs extras {named - extras} that pyproject.toml lacks"


def test_train_commands_compose():
    assert (ROOT / "train.py").is_file()
    trains = [a for _, a in COMMANDS if _kind(a) == "train"]
    assert trains
    for argv in trains:
        overrides = argv[2:]
        assert "-m" not in overrides and "--multirun" not in overrides
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            cfg = compose(config_name="train", overrides=overrides)
        for o in overrides:  # each dotted override landed where it says
            key, value = o.split("=", 1)
            if "." in key:
                assert str(OmegaConf.select(cfg, key)) == value, o


def test_masks_commands_compose():
    from psplat.masks.cli import compose_config, to_overrides

    masks = [a for _, a in COMMANDS if _kind(a) == "masks"]
    assert masks
    for argv in masks:
        cfg = compose_config(to_overrides(argv[3:]))
        assert cfg.scene == argv[3]
        for o in argv[4:]:
            group, option = o.split("=", 1)
            assert cfg[group].name == option, o


def test_run_commands_execute(tiny_run, tmp_path):
    """edit, export_objects, render, eval.cli and the picture script, on the tiny run."""
    runs = [a for _, a in COMMANDS if _kind(a) in ("module", "picture")]
    assert {a[2] for a in runs if a[1] == "-m"} == EXECUTED_MODULES
    for argv in runs:
        args = _substitute(argv, tiny_run, tmp_path)
        if argv[1] == "-m":
            _run_module(argv[2], args[3:])
        else:
            _run_script(ROOT / argv[1], args[2:])
    # what they say they write
    assert (Path(f"{tiny_run}_no_lamp") / ".hydra" / "config.yaml").exists()
    assert (tiny_run / "objects" / "objects.json").exists()
    assert (tiny_run / "renders" / "video_orbit.mp4").exists()
    assert (tmp_path / "readme_panels.png").exists()


def test_view_command_serves(tiny_run):
    pytest.importorskip("viser", reason="the viewer extra (pip install -e '.[viewer]') is not installed")
    views = [a for _, a in COMMANDS if _kind(a) == "view"]
    assert views
    for argv in views:
        args = _substitute(argv, tiny_run, tiny_run)
        port = _free_port()
        if "--port" in args:
            args[args.index("--port") + 1] = str(port)
        else:
            args += ["--port", str(port)]
        proc = subprocess.Popen([sys.executable, *args[1:]], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        try:
            deadline, ok = time.time() + 90, False
            while time.time() < deadline and proc.poll() is None and not ok:
                try:
                    ok = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).status == 200
                except OSError:
                    time.sleep(0.5)
            assert ok, f"{' '.join(args)} did not serve: exit {proc.poll()}"
        finally:
            proc.terminate()
            out = proc.communicate(timeout=30)[0]
        assert "Traceback" not in out, out
