"""`python -m psplat.masks <scene> segmenter=grounded_sam|mask2former [vocab=...] [key=value ...]`.

The config is conf/masks/masks.yaml (groups segmenter/ and vocab/), composed with Hydra; the
scene folder may be given first (positional) or as scene=...; `--frames 0,10,20` and
`--stride N` are shorthands for frames=[0,10,20] and stride=N.
"""

from __future__ import annotations

import sys
from pathlib import Path

from psplat.conf import CONF_DIR
from psplat.masks.models import quiet_transformers, require_transformers
from psplat.masks.run import label_scene, segmenter_class

CONF = CONF_DIR / "masks"


def to_overrides(argv: list[str]) -> list[str]:
    """Command-line words -> Hydra overrides (positional scene, --frames, --stride)."""
    out, words = [], list(argv)
    while words:
        word = words.pop(0)
        if word in ("--frames", "--stride"):
            if not words:
                raise SystemExit(f"{word} needs a value")
            value = words.pop(0)
            out.append(f"frames=[{value}]" if word == "--frames" else f"stride={value}")
        elif word.startswith(("--frames=", "--stride=")):
            key, value = word[2:].split("=", 1)
            out.append(f"frames=[{value}]" if key == "frames" else f"stride={value}")
        elif "=" not in word and not word.startswith("-"):
            out.append(f"scene={word}")
        else:
            out.append(word)
    return out


def compose_config(overrides: list[str]):
    from hydra import compose, initialize_config_dir

    if not CONF.is_dir():
        raise FileNotFoundError(f"{CONF}: the masks config folder is missing (install psplat from "
                                "its source tree: pip install -e '.[masks]')")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="masks", overrides=overrides)


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__.strip())
        for group in ("segmenter", "vocab"):
            names = sorted(p.stem for p in (CONF / group).glob("*.yaml"))
            print(f"{group}=: {' | '.join(names)}")
        print(f"\nConfig: {CONF / 'masks.yaml'}")
        raise SystemExit(0)
    from omegaconf import OmegaConf

    cfg = compose_config(to_overrides(argv))
    if OmegaConf.is_missing(cfg, "scene"):
        raise SystemExit("give the scene folder: python -m psplat.masks <scene> [segmenter=...]")
    require_transformers()
    quiet_transformers()
    if cfg.model_path:
        apply_model_path(cfg)
    summary = label_scene(cfg)
    print(f"{cfg.scene}: {summary['labelled']} frame(s) labelled with {cfg.segmenter.name}, "
          f"{summary['skipped']} already done" + (f"; preview: {summary['preview']}"
                                                   if "preview" in summary else ""))
    return summary


def apply_model_path(cfg) -> None:
    """model_path=DIR: the mask2former model folder, or for grounded_sam DIR/detector + DIR/sam."""
    segmenter_class(cfg).use_model_path(cfg.segmenter, Path(str(cfg.model_path)).expanduser())
