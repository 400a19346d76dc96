"""`python -m psplat.masks` end to end with tiny random models on the synthetic scene's frames."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from psplat.data import load_scene
from psplat.data.classes import ClassTable
from psplat.masks.cli import main
from psplat.masks.models import MissingWeightsError
from psplat.masks.vocab import VocabularyError

ROOT = Path(__file__).resolve().parents[2]
# Random weights score everything near 0.5: thresholds 0 make every query a detection, so the
# whole chain (boxes -> SAM -> painting; queries -> reduction) runs on many segments.
OPEN_GSAM = ["segmenter.box_threshold=0.0", "segmenter.text_threshold=0.0", "progress=false"]
OPEN_M2F = ["segmenter.object_mask_threshold=0.0", "segmenter.overlap_threshold=0.0", "progress=false"]


def _read(root: Path, folder: str, frame: str) -> np.ndarray:
    return cv2.imread(str(root / folder / f"{frame}.png"), cv2.IMREAD_UNCHANGED)


def _check_masks(root: Path, frames: list[str], classes: ClassTable) -> int:
    """Files, dtypes, sizes, id ranges; per-frame ids 1..n on things only. -> total things."""
    things = 0
    thing_ids = np.array(classes.thing_ids)
    for f in frames:
        sem, inst = _read(root, "pseudo_semantic", f), _read(root, "pseudo_instance", f)
        assert sem.dtype == inst.dtype == np.uint16 and sem.shape == inst.shape == (36, 48)
        assert sem.max() < classes.num_classes
        is_thing = np.isin(sem, thing_ids)
        assert (inst[~is_thing] == 0).all() and (inst[is_thing] > 0).all()
        ids = np.unique(inst[inst > 0])
        assert ids.tolist() == list(range(1, len(ids) + 1))
        for i in ids:  # one class per instance segment
            assert len(np.unique(sem[inst == i])) == 1
        things += len(ids)
    return things


def test_grounded_sam_writes_resumes_and_overwrites(raw_scene, grounded_sam_dir):
    classes_before = (raw_scene / "classes.json").read_text()
    args = [str(raw_scene), "segmenter=grounded_sam", f"model_path={grounded_sam_dir}", "vocab=file",
            f"vocab.path={raw_scene / 'classes.json'}", "--frames", "0,1,2,3,4,5", "--stride", "2",
            *OPEN_GSAM]
    summary = main(args)
    frames = ["0", "2", "4"]
    assert summary["labelled"] == 3 and summary["skipped"] == 0
    assert sorted(p.stem for p in (raw_scene / "pseudo_semantic").iterdir()) == frames
    classes = ClassTable.load(raw_scene / "classes.json")
    assert (raw_scene / "classes.json").read_text() == classes_before  # checked, not rewritten
    assert _check_masks(raw_scene, frames, classes) > 0
    record = json.loads((raw_scene / "pseudo_masks.json").read_text())
    assert record["segmenter"]["name"] == "grounded_sam" and record["segmenter"]["box_threshold"] == 0.0
    mosaic = cv2.imread(summary["preview"])
    assert mosaic is not None and mosaic.shape[1] == 2 * 3 * 48  # 2 columns of image|sem|inst

    # resume: nothing to do (and no model is even loaded: a bad path would fail otherwise)
    again = main([*args[:2], "model_path=/nonexistent", *args[3:]])
    assert again["labelled"] == 0 and again["skipped"] == 3
    # a lost frame is redone, the others are not touched
    stamp = os.stat(raw_scene / "pseudo_semantic" / "4.png").st_mtime_ns
    (raw_scene / "pseudo_instance" / "2.png").unlink()
    assert main(args)["labelled"] == 1
    assert os.stat(raw_scene / "pseudo_semantic" / "4.png").st_mtime_ns == stamp
    # other settings without overwrite: refused; with overwrite: relabelled
    with pytest.raises(ValueError, match="other settings.*segmenter"):
        main([*args, "segmenter.nms_iou=0.3"])
    out = main([*args, "overwrite=true", "--frames", "4"])  # same settings: a subset is fine
    assert out["labelled"] == 1 and out["frames"] == 1
    assert os.stat(raw_scene / "pseudo_semantic" / "4.png").st_mtime_ns != stamp
    with pytest.raises(ValueError, match="subset of frames would leave frame.s. 0, 2"):
        main([*args, "segmenter.nms_iou=0.3", "overwrite=true", "--frames", "4"])


def test_mask2former_writes_scannet21_classes_and_the_masks_train(raw_scene, mask2former_dir, tmp_path):
    (raw_scene / "classes.json").unlink()
    summary = main([str(raw_scene), "segmenter=mask2former", f"model_path={mask2former_dir}",
                    "batch_size=3", *OPEN_M2F])
    assert summary["labelled"] == 10
    classes = ClassTable.load(raw_scene / "classes.json")
    assert classes.num_classes == 22 and classes.names[14] == "refridgerator"
    assert classes.thing_ids == [4, 5, 6, 14, 15, 16, 17, 18, 20]
    _check_masks(raw_scene, [str(i) for i in range(10)], classes)
    assert any(_read(raw_scene, "pseudo_semantic", str(i)).any() for i in range(10))

    # round trip: the written masks are read by data=scannet and train
    scene = load_scene(raw_scene)
    assert scene.pseudo_semantic.shape == (10, 36, 48) and scene.classes == classes
    np.testing.assert_array_equal(scene.pseudo_instance[5].numpy(), _read(raw_scene, "pseudo_instance", "5"))
    from psplat.train.job import train

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[
            "data=scannet", f"data.root={raw_scene}", "data.image_size=null", "data.init.stride=2",
            "trainer=fast", "trainer.max_steps=4", "trainer.val_every=4", "trainer.checkpoint_every=4",
            "trainer.progress_bar=false", "trainer.num_threads=1", "logger=none",
            f"output_dir={tmp_path / 'run'}", "base.densify.refine_start_iter=2",
            "base.densify.refine_every=2"])
    metrics = train(cfg)
    assert metrics["train/steps"] == 4 and np.isfinite(metrics["test/psnr"])
    assert "pseudo/miou" in metrics


def test_mask2former_default_thresholds_keep_nothing_from_random_weights(raw_scene, mask2former_dir):
    # Random logits over 134 classes never reach probability 0.8: every pixel void.
    (raw_scene / "classes.json").unlink()
    main([str(raw_scene), "segmenter=mask2former", f"model_path={mask2former_dir}", "progress=false",
          "--frames", "1", "preview.frames=0"])
    assert not _read(raw_scene, "pseudo_semantic", "1").any()
    assert not (raw_scene / "pseudo_semantic" / "2.png").exists()
    assert not (raw_scene / "preview").exists()


def test_missing_weights_say_how_to_get_them(raw_scene, tmp_path):
    (raw_scene / "classes.json").unlink()
    with pytest.raises(MissingWeightsError, match=r"segmenter.model.path=.*hf download"):
        main([str(raw_scene), "segmenter=mask2former", f"model_path={tmp_path / 'none'}"])
    with pytest.raises(MissingWeightsError, match=r"Hugging Face cache.*hf download psplat-test/absent"):
        main([str(raw_scene), "segmenter=mask2former", "segmenter.model.model=psplat-test/absent"])
    with pytest.raises(MissingWeightsError, match="segmenter.detector.path"):
        main([str(raw_scene), "segmenter=grounded_sam", f"model_path={tmp_path / 'none'}"])


def test_vocabulary_errors_come_before_any_model(raw_scene):
    with pytest.raises(VocabularyError, match="use vocab=scannet21"):
        main([str(raw_scene), "segmenter=mask2former", "vocab=scannetpp"])
    # the synthetic scene's classes.json is not scannet21
    with pytest.raises(VocabularyError, match="classes.json: the scene's class table has 10"):
        main([str(raw_scene), "segmenter=grounded_sam"])
    with pytest.raises(ValueError, match=r"frames=\['99'\]"):
        main([str(raw_scene), "vocab=file", f"vocab.path={raw_scene / 'classes.json'}", "frames=[99]"])


def test_masks_from_elsewhere_are_not_resumed(synthetic_root, tmp_path, mask2former_dir):
    # The synthetic scene ships its own pseudo masks and no pseudo_masks.json.
    import shutil

    root = tmp_path / "scene"
    shutil.copytree(synthetic_root, root)
    (root / "classes.json").unlink()
    with pytest.raises(ValueError, match="frame.s. 0, 1.*not made by psplat.masks.*overwrite=true"):
        main([str(root), "segmenter=mask2former", f"model_path={mask2former_dir}", "--frames", "0,1"])
    # replacing only some of them would leave the scene with masks of two origins
    with pytest.raises(ValueError, match="subset of frames would leave frame.s. 2, 3"):
        main([str(root), "segmenter=mask2former", f"model_path={mask2former_dir}", "--frames", "0,1",
              "overwrite=true"])
    out = main([str(root), "segmenter=mask2former", f"model_path={mask2former_dir}",
                "overwrite=true", "progress=false", "preview.frames=0"])
    assert out["labelled"] == 10


def test_module_command_line(raw_scene, mask2former_dir):
    (raw_scene / "classes.json").unlink()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "psplat.masks", str(raw_scene), "segmenter=mask2former",
                          f"model_path={mask2former_dir}", "--frames", "0,5", "progress=false"],
                         capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "2 frame(s) labelled with mask2former" in run.stdout
    assert sorted(p.name for p in (raw_scene / "pseudo_semantic").iterdir()) == ["0.png", "5.png"]
