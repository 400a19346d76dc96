"""The default checkpoints, when a machine has them (HF cache or PSPLAT_MASKS_MODEL_PATH): skipped
here, where no weights exist. Run with `python -m pytest -q tests/masks -m slow` elsewhere."""

import os

import pytest

from psplat.masks.cli import main
from psplat.masks.models import MissingWeightsError

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("segmenter, vocab", [("grounded_sam", "file"), ("mask2former", "scannet21")])
def test_default_checkpoint_labels_two_frames(raw_scene, segmenter, vocab):
    args = [str(raw_scene), f"segmenter={segmenter}", "--frames", "0,5", "progress=false"]
    if vocab == "file":
        args += ["vocab=file", f"vocab.path={raw_scene / 'classes.json'}"]
    else:
        (raw_scene / "classes.json").unlink()
    if os.environ.get("PSPLAT_MASKS_MODEL_PATH"):
        args.append(f"model_path={os.environ['PSPLAT_MASKS_MODEL_PATH']}/{segmenter}")
    try:
        summary = main(args)
    except MissingWeightsError as e:
        pytest.skip(f"no weights here: {str(e)[:120]}")
    assert summary["labelled"] == 2
