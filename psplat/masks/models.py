"""Loading Hugging Face models from a local folder or the Hugging Face cache, never the network.

`transformers` is the optional extra `masks`; it is imported here, lazily, so `import psplat`
never needs it.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

INSTALL_HINT = "pip install 'psplat[masks]'"


class MissingWeightsError(FileNotFoundError):
    """A segmenter's weights are neither at the given path nor in the Hugging Face cache."""


def require_transformers():
    try:
        import transformers
    except ImportError as e:  # the optional extra is not installed
        raise ImportError(f"psplat.masks needs Hugging Face transformers: run `{INSTALL_HINT}`") from e
    return transformers


def hf_cache_dir() -> str:
    from huggingface_hub import constants

    return str(constants.HF_HUB_CACHE)


def load_pretrained(loader, model_id: str, path: str | None, key: str):
    """loader.from_pretrained(path or model_id) offline; a clear error says how to get the weights.

    key: the config key that takes a local folder (e.g. segmenter.sam.path).
    """
    source = str(Path(path).expanduser()) if path else model_id
    if path and not (Path(source) / "config.json").is_file() and not \
            any(Path(source).glob("*config.json")):
        raise MissingWeightsError(
            f"{key}={path}: no Hugging Face model folder there (expected config.json and weights "
            f"as written by save_pretrained or `hf download {model_id} --local-dir {path}`)")
    try:
        return loader.from_pretrained(source, local_files_only=True)
    except (OSError, ValueError) as e:
        where = f"at {source}" if path else f"in the Hugging Face cache ({hf_cache_dir()})"
        raise MissingWeightsError(
            f"no weights for {model_id!r} {where}. psplat never downloads them. On a machine with "
            f"internet run `hf download {model_id}` (huggingface_hub's CLI; older versions: "
            f"`huggingface-cli download {model_id}`) and copy its cache folder to this machine's "
            f"HF cache (HF_HOME / HF_HUB_CACHE), or download with `--local-dir DIR` and pass "
            f"{key}=DIR (or model_path=, see conf/masks/masks.yaml). Cause: {e}") from e


def pick_device(name: str) -> torch.device:
    """'auto' -> the first CUDA device when present, else the CPU; or any torch device name."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={name}: CUDA is not available here (use device=auto or cpu)")
    return device


def quiet_transformers() -> None:
    """Silence the 'falling back to the PIL image processor' notices (torchvision is optional)."""
    os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")
    require_transformers().logging.set_verbosity_error()
