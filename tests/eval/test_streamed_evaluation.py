"""evaluate_run scores and exports frame by frame: its predictions/ and metrics equal the
stacked computation (all renders held, the scene-level small-segment rule on the whole stack)."""

import numpy as np
import torch

from psplat.eval.config import EvalConfig
from psplat.eval.export import read_export
from psplat.eval.metrics import evaluate_panoptic
from psplat.predict.fusion import drop_small_segments
from psplat.predict.pipeline import render_frames
from psplat.tools.run_folder import load_run

from .tiny_run import train_tiny_run


def test_streamed_export_and_metrics_equal_the_stacked_ones(tmp_path):
    # A large min_segment_frac on an 8-step run: many stray segments are dropped, so frames
    # written before the rule was known must have been rewritten.
    frac = 0.02
    run, metrics = train_tiny_run(tmp_path, f"eval.min_segment_frac={frac}", "eval.gaussian_grouping=null")
    loaded = load_run(run)
    scene = loaded.scene
    ecfg = EvalConfig(min_segment_frac=frac, gaussian_grouping=None)
    frames = render_frames(loaded.module, scene, ecfg)
    sem = torch.stack([f["panoptic_semantic"] for f in frames])
    ins = torch.stack([f["panoptic_instance"] for f in frames])
    thing_ids = torch.as_tensor(scene.classes.thing_ids)
    kept_sem, kept_ins = drop_small_segments(sem, ins, thing_ids, int(frac * sem.numel()))
    assert (kept_ins != ins).any()  # the rule did drop something
    names, p_sem, p_ins, g_sem, g_ins, classes = read_export(run / "predictions")
    ids = ecfg.frame_ids(scene)
    assert names == [scene.frame_names[i] for i in ids]
    np.testing.assert_array_equal(p_sem, kept_sem.numpy())
    np.testing.assert_array_equal(p_ins, kept_ins.numpy())
    gt_sem, gt_inst = scene.load_ground_truth(ids, ecfg.image_size)
    np.testing.assert_array_equal(g_sem, gt_sem.numpy())
    stacked = evaluate_panoptic(kept_sem, kept_ins, gt_sem, gt_inst, scene.classes,
                                robust_threshold=ecfg.robust_threshold)
    for key in ("pq", "pq_things", "miou", "mcov", "pq_pl"):
        assert metrics[f"test/{key}"] == stacked[key], key
    assert sorted(p.stem for p in (run / "renders").glob("*.png")) == sorted(names)
