"""`psplat <command> ...`: the one console entry point (pyproject.toml [project.scripts]).

    psplat train [--config-dir DIR] [group=option ...] [key=value ...]   Hydra, as `python train.py`
    psplat view|edit|export|render|masks|convert|eval|report ...         the tools' own arguments
    psplat --help                                                        the commands, one line each

`psplat train` composes psplat's config tree from the package itself (`pkg://psplat.conf`), so it
works from any folder after a plain `pip install .`; `--config-dir DIR` (Hydra's flag) adds a
folder of the user's own yaml files to the search path (e.g. DIR/data/myroom.yaml -> data=myroom).

Errors a person can act on (a bad scene or file, a bad config value, a missing extra or weights,
an unwritable output folder) print one short block on stderr -- what is wrong, where, what to do
-- and exit with status 2.  `--debug` (anywhere on the line) or HYDRA_FULL_ERROR=1 shows the full
traceback instead.  Anything else is a bug and keeps its traceback (status 1).
"""

from __future__ import annotations

import errno
import importlib
import math
import os
import re
import sys
from typing import Callable

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import CompactHydraException
from hydra.types import RunMode
from omegaconf import DictConfig

from psplat.errors import UserError, install_hint

# name -> (module whose main(argv) runs it, one line for `psplat --help`).  Modules are imported
# only when their command runs (importlib): `psplat --help` stays instant, and one tool's missing
# extra never breaks another command.
TOOLS: dict[str, tuple[str, str]] = {
    "view": ("psplat.tools.view.app", "serve a trained run in the browser (viser; extra: viewer)"),
    "edit": ("psplat.tools.edit", "remove or keep objects of a run, written as a new run folder"),
    "export": ("psplat.tools.export_objects", "per-object 3DGS PLYs (SH + labels), background.ply, objects.json"),
    "render": ("psplat.tools.render", "a video of a run (RGB | semantic | instance) along a camera path"),
    "masks": ("psplat.masks.cli", "pseudo masks for a scene with Grounded-SAM / Mask2Former (extra: masks)"),
    "convert": ("psplat.data.convert", "write any readable scene in the ScanNet layout"),
    "eval": ("psplat.eval.cli", "re-score a saved prediction export without retraining"),
    "report": ("psplat.tools.report", "a Hydra multirun folder as the paper's table (Markdown + CSV)"),
}
TRAIN_LINE = "train on a scene, evaluate the held-out frames, export (Hydra overrides, as train.py)"
DEBUG_FLAG = "--debug"
MAX_MESSAGE_LINES = 3

# psplat's error types, by class name (any psplat module: the names survive modules moving), so
# that `psplat` need not import them to recognise them (psplat.train loads lightning: seconds).
_FAMILY_OF_TYPE = {
    "ConfigError": "config",          # psplat.train.config_checks: a config value out of range
    "VocabularyError": "config",      # psplat.masks.vocab
    "CheckpointError": "checkpoint",  # psplat.train.checkpoints: resume= unreadable or of another config
    "DivergenceError": "diverged",    # psplat.train.divergence
    "SceneFormatError": "scene",      # psplat.data.checks: a scene file breaks the layout
    "MissingWeightsError": "weights", # psplat.masks.models
}
# What to do, per family, when the error carries no hint of its own.
_FIX = {
    "config": "change that value (key=value on the command line, or in your --config-dir yaml); "
              "`psplat train --cfg job` prints the composed config",
    "scene": "repair or regenerate the file named above (the scene layout: docs/data.md), or point "
             "data.root at another scene",
    "file": "check the path named above (data.root=, a run folder, a checkpoint or an input file)",
    "checkpoint": "pass a checkpoint of this configuration (<run>/checkpoints/last.ckpt), or drop resume=",
    "weights": "get the weights as the message says (docs/masks.md), or set the path key it names",
    "output": "choose a folder you can write: output_dir=/path (psplat train) or another output path",
    "diverged": "lower the keys named above and start a new run",
}
# Messages with these words already say what to do: no generic fix line after them.
_ALREADY_SAYS = ("choose another", "pip install", "psplat never downloads")
_EXIT = {"diverged": 1}  # training itself failed (not its input): status 1, still without a traceback


# ----------------------------------------------------------------------------- error reports

def error_family(exc: BaseException) -> str | None:
    """Which kind of expected user error `exc` is ("config", "scene", ...), or None for a bug."""
    for cls in type(exc).__mro__:
        family = _FAMILY_OF_TYPE.get(cls.__name__) if cls.__module__.startswith("psplat.") else None
        if family:
            return family
    if isinstance(exc, CompactHydraException):  # bad override, unknown option, missing --config-dir
        return "config"
    if isinstance(exc, ImportError):  # a missing extra: only when we know which extra installs it
        return "extra" if install_hint(exc.name) or "pip install" in str(exc) else None
    if isinstance(exc, UserError):
        return "input"
    if isinstance(exc, PermissionError) or (
            isinstance(exc, OSError) and exc.errno in (errno.EACCES, errno.EROFS, errno.ENOSPC, errno.EDQUOT)):
        return "output"
    if isinstance(exc, (FileNotFoundError, NotADirectoryError, IsADirectoryError, FileExistsError)):
        return "file"
    if isinstance(exc, ValueError):  # psplat's ValueErrors name the key or file they are about
        return "value"
    return None


def _message_lines(text: str) -> list[str]:
    """An error's text as at most MAX_MESSAGE_LINES short lines (Hydra's option lists on one)."""
    lines, out = [ln.strip() for ln in text.strip().splitlines()], []
    i = 0
    while i < len(lines):
        line = lines[i]
        i += 1
        if not line:
            continue
        if line.startswith("Config search path"):  # Hydra's search path listing: --info searchpath
            break
        if re.match(r"Available options in '.*':$", line):  # Hydra lists one option per line
            options = []
            while i < len(lines) and lines[i] and not lines[i].endswith(":"):
                options.append(lines[i])
                i += 1
            line = f"{line} {' | '.join(options)}"
        out.append(line)
    return out[:MAX_MESSAGE_LINES]


def format_error(exc: BaseException, family: str, prog: str) -> str:
    """The block printed for an expected error: what and where (the message), what to do, how
    to get the traceback; at most 6 lines."""
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in text:
        text = f"{exc.filename}: {text}"
    lines = _message_lines(text)
    cause = exc.__cause__
    if isinstance(exc, CompactHydraException) and cause is not None and len(lines) < MAX_MESSAGE_LINES:
        lines += _message_lines(str(cause))[:1]  # OmegaConf's reason ("Key 'foo' is not in struct")
    hint = getattr(exc, "hint", None) or (install_hint(getattr(exc, "name", None)) if family == "extra" else None)
    hint = hint or _FIX.get(family)
    block = [f"{prog}: error: {lines[0]}", *(f"  {ln}" for ln in lines[1:])]
    if hint and hint not in text and not any(s in text for s in _ALREADY_SAYS):
        block.append(f"  fix: {hint}")
    block.append(f"  ({type(exc).__name__}; {DEBUG_FLAG} or HYDRA_FULL_ERROR=1 prints the traceback)")
    return "\n".join(block)


def report(exc: BaseException, prog: str) -> int | None:
    """Print the short block for an expected error and return its exit status; None for a bug
    (the caller re-raises it, traceback and all)."""
    family = error_family(exc)
    if family is None:
        return None
    print(format_error(exc, family, prog), file=sys.stderr)
    return _EXIT.get(family, 2)


def exit_status(exc: SystemExit, prog: str) -> int:
    """A tool's SystemExit: a string is a usage message (printed, status 2), a number its status."""
    if exc.code is None:
        return 0
    if isinstance(exc.code, int):
        return exc.code
    message = re.sub(r"^psplat: error: ", "", str(exc.code))
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def _full_traceback_wanted(argv: list[str]) -> bool:
    """Removes --debug from argv (in place); True with it or with HYDRA_FULL_ERROR=1 set."""
    debug = DEBUG_FLAG in argv
    while DEBUG_FLAG in argv:
        argv.remove(DEBUG_FLAG)
    return debug or os.environ.get("HYDRA_FULL_ERROR", "") not in ("", "0")


def guarded(run: Callable[[], object], prog: str, debug: bool) -> int:
    """run() with expected errors reported as short blocks; returns the exit status."""
    try:
        out = run()
    except SystemExit as e:
        return exit_status(e, prog)
    except Exception as e:
        if debug:
            raise
        status = report(e, prog)
        if status is None:
            raise
        return status
    return out if isinstance(out, int) and not isinstance(out, bool) else 0


# ----------------------------------------------------------------------------- psplat train

_RUN = {"debug": False, "prog": "psplat train"}  # the current train_main call, read inside the Hydra task


@hydra.main(version_base="1.3", config_path="pkg://psplat.conf", config_name="train")
def _train_task(cfg: DictConfig) -> float:
    # importlib: psplat.train.job loads torch and lightning (seconds), not needed for `--help`
    job = importlib.import_module("psplat.train.job")
    try:
        metrics = job.train(cfg)
    except Exception as e:
        # A single run reports here: raised out of the task, Hydra would print its own
        # "Error executing job" line first.  In a sweep the error goes back to Hydra, which
        # finishes the batch's other jobs before it re-raises (then reported by train_main).
        if _RUN["debug"] or HydraConfig.get().mode == RunMode.MULTIRUN:
            raise
        status = report(e, _RUN["prog"])
        if status is None:
            raise
        raise SystemExit(status) from None
    # The value a Hydra sweeper would optimise.
    return float(metrics.get(cfg.get("optimized_metric", "test/psnr"), math.nan))


# Hydra's flags that take a value (`--info` takes one of _INFO optionally).
_VALUE_FLAGS = {"--config-path", "-cp", "--config-name", "-cn", "--config-dir", "-cd", "--cfg", "-c",
                "--package", "-p", "--experimental-rerun"}
_INFO = {"all", "config", "defaults", "defaults-tree", "plugins", "searchpath"}


def split_hydra_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """-> (Hydra's flags with their values, the overrides), so that flags may sit between
    overrides (`a=1 --config-dir D b=2`: Hydra's argparse takes the overrides as one run)."""
    flags, overrides, words = [], [], list(argv)
    while words:
        word = words.pop(0)
        if not word.startswith("-"):
            overrides.append(word)
            continue
        flags.append(word)
        if word in _VALUE_FLAGS and words:
            flags.append(words.pop(0))
        elif word in ("--info", "-i") and words and words[0] in _INFO:
            flags.append(words.pop(0))
    return flags, overrides


def train_main(argv: list[str] | None = None, prog: str = "psplat train") -> int:
    """`psplat train ...` / `python train.py ...`: Hydra's command line (overrides, -m, --cfg,
    --config-dir, --help) with short error blocks; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = _full_traceback_wanted(argv)
    flags, overrides = split_hydra_args(argv)
    if not any(a.startswith("hydra.job.name=") for a in overrides):
        overrides.append("hydra.job.name=train")  # <run>/train.log, whichever file started the run
    argv = flags + overrides
    saved_argv, saved_env = sys.argv, os.environ.get("HYDRA_FULL_ERROR")
    # Hydra re-raises instead of printing its trimmed traceback; the short block is printed here.
    os.environ["HYDRA_FULL_ERROR"] = "1"
    _RUN.update(debug=debug, prog=prog)
    sys.argv = [prog, *argv]  # hydra.main reads its command line from sys.argv
    try:
        return guarded(_train_task, prog, debug)
    finally:
        sys.argv = saved_argv
        if saved_env is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = saved_env


# ----------------------------------------------------------------------------- psplat <tool>

def run_tool(name: str, argv: list[str], debug: bool = False) -> int:
    """The tool's main(argv); its return value is the status when it is an int, else 0."""
    module, _ = TOOLS[name]
    return guarded(lambda: importlib.import_module(module).main(argv), f"psplat {name}", debug)


def usage() -> str:
    width = max(map(len, ["train", *TOOLS]))
    rows = [f"  {'train':<{width}}  {TRAIN_LINE}"] + [f"  {n:<{width}}  {line}" for n, (_, line) in TOOLS.items()]
    return "\n".join([
        "usage: psplat [--debug] <command> [arguments ...]", "",
        "PanopticSplatting: end-to-end panoptic Gaussian splatting.", "", "commands:", *rows, "",
        "`psplat <command> --help` lists a command's options (psplat train --help: Hydra's groups).",
        f"{DEBUG_FLAG} (or HYDRA_FULL_ERROR=1) prints full tracebacks instead of short error messages."])


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if argv[0] == "--version":
        print(f"psplat {importlib.import_module('psplat').__version__}")
        return 0
    debug = _full_traceback_wanted(argv)
    if not argv:
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name == "train":
        return train_main(rest + ([DEBUG_FLAG] if debug else []))
    if name not in TOOLS:
        print(f"psplat: error: unknown command '{name}' (commands: train, {', '.join(TOOLS)}; "
              "psplat --help)", file=sys.stderr)
        return 2
    return run_tool(name, rest, debug)


if __name__ == "__main__":
    sys.exit(main())
