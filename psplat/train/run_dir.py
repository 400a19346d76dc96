"""The run folder: writable before anything runs, cleared of an earlier run's results, and
metrics.json written atomically as the run's last step; native crashes print Python stacks.

* `prepare_run_dir(run_dir)`: the folder must be writable; results an earlier run left there
  (metrics.json, predictions/, renders/, panels/, point_cloud.ply) are removed first, so a crash
  never leaves another run's numbers looking like this one's.
* `RunDirCheck`: the same check as a Hydra callback, before Hydra's log handler opens the folder.
* `write_metrics(run_dir, metrics)`: metrics.json written atomically, last.
"""

from __future__ import annotations

import faulthandler
import json
import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path

from hydra.experimental.callback import Callback as HydraCallback

log = logging.getLogger("psplat")

# Files and folders only a finished run writes; a new run into the same folder clears them.
RESULT_FILES = ("metrics.json", "point_cloud.ply")
RESULT_DIRS = ("predictions", "renders", "panels")


def prepare_run_dir(run_dir: str | Path) -> Path:
    """Create run_dir, check it is writable, and remove results a previous run left in it."""
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=run_dir):
            pass
    except OSError as e:
        raise PermissionError(f"run folder {run_dir} is not writable ({e.strerror or e}); choose another "
                              "with output_dir=/path (or hydra.run.dir=/path)") from None
    stale = [run_dir / n for n in RESULT_FILES if (run_dir / n).exists()]
    stale += [run_dir / n for n in RESULT_DIRS if (run_dir / n).exists()]
    if stale:
        log.warning("run folder %s holds results of an earlier run; removing %s", run_dir,
                    ", ".join(p.name for p in stale))
        for p in stale:
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    return run_dir


def write_metrics(run_dir: str | Path, metrics: dict[str, float]) -> Path:
    """metrics.json, written to a temporary file and renamed: readers never see half a file."""
    path = Path(run_dir) / "metrics.json"
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(metrics, indent=1, sort_keys=True))
    os.replace(tmp, path)
    return path


def _check_writable_dir(path: Path, key: str) -> None:
    """path (to be created) must be a folder this process can write: the nearest existing
    ancestor must be a writable folder.  Raises PermissionError naming `key` and the path."""
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        what = "is a file" if probe.exists() and not probe.is_dir() else "is not writable"
        raise PermissionError(f"{key}={path}: cannot write the run folder ({probe} {what}); choose another "
                              f"with {key}=/path")


class RunDirCheck(HydraCallback):
    """Hydra callback (conf/train.yaml `hydra.callbacks`): checks the run / sweep folder before
    Hydra opens its log file there, which otherwise fails as "Unable to configure handler 'file'"
    without the path.  Hydra turns a callback's exceptions into warnings, so this exits itself
    (SystemExit: the message on stderr, exit code 1)."""

    @staticmethod
    def _check(path, key: str) -> None:
        try:
            _check_writable_dir(Path(str(path)), key)
        except PermissionError as e:
            raise SystemExit(f"psplat: error: {e}") from None

    def on_run_start(self, config, **kwargs) -> None:
        self._check(config.hydra.run.dir, "hydra.run.dir")

    def on_multirun_start(self, config, **kwargs) -> None:
        self._check(config.hydra.sweep.dir, "hydra.sweep.dir")



def enable_crash_traces() -> None:
    """On SIGSEGV / SIGFPE / SIGABRT / SIGBUS / SIGILL, print every thread's Python traceback to
    stderr before the process dies (the standard library's faulthandler).

    Why: a fault inside a compiled kernel (numba, torch) kills a run with nothing but
    "Segmentation fault"; the traceback says which kernel and which step of the loop.  One
    default job was seen to die so (issue 33; docs/performance.md).
    """
    if not faulthandler.is_enabled():
        faulthandler.enable(file=sys.stderr, all_threads=True)
