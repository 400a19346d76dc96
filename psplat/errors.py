"""Errors a person can act on, and the optional extras that provide missing modules.

`psplat` commands (psplat/cli.py) print these as one short block on stderr (what is wrong,
where, what to do) and exit with status 2; the traceback only with `--debug` or
HYDRA_FULL_ERROR=1.  psplat's own error types (SceneFormatError, ConfigError, ...) are
ValueErrors / FileNotFoundErrors with messages that name the file, frame or config key; the
command layer keys on those.  `UserError` is the common base a new error type can derive from
(alongside the builtin it already is) so that the command layer needs no list of types.

This module imports nothing from psplat: every layer may raise from it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

# Top-level module -> the psplat extra that installs it (pyproject.toml [project.optional-dependencies]).
EXTRA_OF_MODULE = {
    "pycolmap": "colmap",
    "transformers": "masks",
    "viser": "viewer",
    "nerfview": "viewer",
    "splines": "viewer",
    "jaxtyping": "viewer",
    "imageio": "viewer",
    "imageio_ffmpeg": "viewer",
    "matplotlib": "plots",
    "tensorboard": "tensorboard",
    "tensorboardX": "tensorboard",
    "plyfile": "dev",
    "hydra_plugins": "launchers",
}


class UserError(Exception):
    """Base of errors caused by the input (files, config values, environment), not by a bug.

    `hint` (optional) says what to do; the message itself says what is wrong and where."""

    hint: str | None = None

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        if hint is not None:
            self.hint = hint


class MissingExtraError(UserError, ImportError):
    """An optional dependency is not installed; names the pip command that installs it."""

    def __init__(self, module: str, extra: str, needed_for: str):
        self.extra = extra
        super().__init__(f"{needed_for} needs the Python package '{module}', which is not installed",
                         hint=f"pip install 'psplat[{extra}]'")
        self.name = module  # ImportError's attribute: the module that is missing


def install_hint(module: str | None) -> str | None:
    """`pip install 'psplat[<extra>]'` for a module an extra provides, else None."""
    if not module:
        return None
    extra = EXTRA_OF_MODULE.get(module.split(".", 1)[0])
    return f"pip install 'psplat[{extra}]'" if extra else None


def require_module(module: str, needed_for: str, extra: str | None = None) -> ModuleType:
    """import `module`, or raise MissingExtraError saying which extra installs it.

    needed_for: what the user asked for, in their words (e.g. "logger=tensorboard")."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        if e.name is None or module.split(".")[0] != e.name.split(".")[0]:
            raise  # the module exists but one of *its* imports is broken: a real bug, keep the trace
        extra = extra or EXTRA_OF_MODULE.get(module.split(".", 1)[0], "dev")
        raise MissingExtraError(module, extra, needed_for) from e


__all__ = ["UserError", "MissingExtraError", "EXTRA_OF_MODULE", "install_hint", "require_module"]
