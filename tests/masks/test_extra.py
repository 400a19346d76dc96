"""The masks extra stays optional: importing psplat never loads transformers; a missing extra
is an error naming the pip command."""

import subprocess
import sys

import pytest

from psplat.masks.grounded_sam import chunk_prompts


def test_importing_psplat_and_the_masks_modules_never_loads_transformers():
    code = ("import sys, psplat, psplat.data, psplat.masks.run, psplat.masks.cli, psplat.masks.detection, "
            "psplat.masks.reduction; assert 'transformers' not in sys.modules, 'transformers imported'")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-1500:]


def test_missing_extra_names_the_install_command(monkeypatch):
    from psplat.masks.models import require_transformers

    monkeypatch.setitem(sys.modules, "transformers", None)  # makes `import transformers` fail
    with pytest.raises(ImportError, match=r"pip install 'psplat\[masks\]'"):
        require_transformers()


def test_the_tiny_detector_needs_two_captions_for_the_scene(grounded_sam_dir, synthetic_root):
    # The end-to-end Grounded-SAM test therefore also runs the caption-splitting path.
    from transformers import AutoProcessor

    from psplat.data.classes import ClassTable

    tok = AutoProcessor.from_pretrained(grounded_sam_dir / "detector").tokenizer
    names = ClassTable.load(synthetic_root / "classes.json").names[1:]
    counts = [len(tok(n, add_special_tokens=False)["input_ids"]) for n in names]
    assert len(chunk_prompts(counts, 16)) == 2
