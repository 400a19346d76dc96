"""The ladder report: grouping over model seeds, held-out rooms apart, per-class counts from the
exports, the minimum-segment-size re-scoring, and the plot."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml

from psplat.data.classes import ClassInfo, ClassTable
from psplat.eval.export import write_export
from psplat.predict.fusion import drop_small_segments
from psplat.tools.robustness import cells, collect, main

CLASSES = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "wall", False), ClassInfo(2, "chair", True)))


def _gt():
    sem = np.ones((2, 12, 16), np.int64)
    inst = np.zeros_like(sem)
    sem[:, 2:8, 2:8], inst[:, 2:8, 2:8] = 2, 1  # one chair, 72 px over the two frames
    return sem, inst


def _job(root, name, room, scale, seed, pq, sliver=False):
    job = root / name
    (job / ".hydra").mkdir(parents=True)
    cfg = {"seed": seed, "data": {"synthetic": {"seed": room, "noise_scale": scale, "noise_kind": "all"}}}
    (job / ".hydra" / "config.yaml").write_text(yaml.safe_dump(cfg))
    (job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(
        [f"data.synthetic.seed={room}", f"data.synthetic.noise_scale={scale}", f"seed={seed}", "logger=none"]))
    (job / "metrics.json").write_text(json.dumps({"test/pq": pq, "test/pq_things": pq / 2, "test/miou": 0.8,
                                                  "test/mcov": 0.7, "test/psnr": 30.0, "test/rq_things": 0.5}))
    gs, gi = _gt()
    ps, pi = gs.copy(), gi.copy()
    if sliver:  # a 3-pixel false-positive chair segment on the wall
        ps[0, 10, 10:13], pi[0, 10, 10:13] = 2, 2
    write_export(job / "predictions", ["0", "1"], ps, pi, gs, gi, CLASSES)
    return job


def test_cells_average_over_model_seeds_only(tmp_path):
    _job(tmp_path, "a", 0, 1.0, 0, 0.9)
    _job(tmp_path, "b", 0, 1.0, 1, 0.7)
    _job(tmp_path, "c", 0, 2.0, 0, 0.5)
    _job(tmp_path, "d", 5, 1.0, 0, 0.6)
    table = cells(collect([tmp_path]))
    assert set(table) == {("default", "all", 0, 1.0), ("default", "all", 0, 2.0), ("default", "all", 5, 1.0)}
    mean, std, n = table[("default", "all", 0, 1.0)]["test/pq"]
    assert (mean, n) == (pytest.approx(0.8), 2) and std == pytest.approx(np.std([0.9, 0.7], ddof=1))


def test_drop_small_segments_matches_brute_force():
    rng = np.random.default_rng(0)
    sem = rng.integers(0, 3, (3, 9, 9))
    inst = np.where(sem == 2, rng.integers(0, 4, sem.shape), 0)
    s, i = (t.numpy() for t in drop_small_segments(torch.from_numpy(sem), torch.from_numpy(inst),
                                                   torch.tensor([2]), 8))
    for f, y, x in np.ndindex(sem.shape):
        size = ((sem == sem[f, y, x]) & (inst == inst[f, y, x])).sum()
        small = sem[f, y, x] == 2 and inst[f, y, x] > 0 and size < 8
        assert (s[f, y, x], i[f, y, x]) == ((0, 0) if small else (sem[f, y, x], inst[f, y, x]))


def test_report_tables_plot_and_min_segment(tmp_path, capsys):
    runs = tmp_path / "runs"
    _job(runs, "a", 0, 1.0, 0, 0.9, sliver=True)
    _job(runs, "b", 5, 1.0, 0, 0.6)
    png, md = tmp_path / "ladder.png", tmp_path / "out.md"
    assert main([str(runs), "--heldout", "5", "--png", str(png), "--md", str(md), "--per-class",
                 "--min-segment-px", "5"]) == 0
    text = md.read_text()
    assert "| default | all x1 | 0 | 1 | 90.0 | 45.0 |" in text
    assert "5 (held out)" in text and "held out: 5" in text and "tuned: 0" in text
    assert "chair 1/1/0" in text  # room 0: the chair matched, the sliver a false positive
    # Wall IoU 309/312 and things PQ 1 / (1 + 0.5) with the sliver; dropped at >= 5 px it is void
    # (not a false positive, and void pixels leave the wall IoU alone): both 1.
    row = next(line for line in text.splitlines() if line.startswith("| default | all x1 | 0 |") and " / " in line)
    assert "82.9 / 66.7 | 100.0 / 100.0" in row
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert main([str(tmp_path / "nothing")]) == 2


def test_min_segment_option_is_validated_and_defaults_to_the_measured_value():
    from psplat.eval.config import EvalConfig

    assert EvalConfig().min_segment_frac == 0.001
    assert EvalConfig.from_mapping({"min_segment_frac": 0.001}).min_segment_frac == 0.001
    with pytest.raises(ValueError, match="min_segment_frac"):
        EvalConfig.from_mapping({"min_segment_frac": 1.5})
    sem = torch.tensor([[[2, 2, 1], [1, 1, 1]]])
    inst = torch.tensor([[[1, 1, 0], [0, 0, 0]]])
    assert drop_small_segments(sem, inst, torch.tensor([2]), 0)[0] is sem  # 0 px: untouched
