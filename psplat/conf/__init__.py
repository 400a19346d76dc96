"""The Hydra config tree (yaml files in the folders beside this one), shipped inside the package
so that an installed psplat finds it (Hydra search path `pkg://psplat.conf`). A checkout has a
top-level `conf` link to this folder, so `python train.py` and tests read the same files."""

from pathlib import Path

CONF_DIR = Path(__file__).resolve().parent
