"""psplat.tools.report on a hand-made multirun folder: rows, a failed job, and seed aggregation."""

import json
import statistics

import pytest
import yaml

from psplat.tools.report import aggregate_seeds, collect, main, table


def _job(root, name, overrides, metrics):
    d = root / name
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    if metrics is not None:
        (d / "metrics.json").write_text(json.dumps(metrics))


def _multirun(tmp_path):
    root = tmp_path / "mr"
    _job(root, "0", ["experiment=bases", "base=3dgs", "seed=0"], {"test/pq": 0.90, "gaussians/count": 100})
    _job(root, "1", ["experiment=bases", "base=3dgs", "seed=1"], {"test/pq": 0.80, "gaussians/count": 200})
    _job(root, "2", ["experiment=bases", "base=2dgs", "seed=0"], {"test/pq": 0.70, "gaussians/count": 50})
    _job(root, "3", ["experiment=bases", "base=2dgs", "seed=1"], None)  # crashed
    return root


def test_rows_per_job_hide_the_experiment_and_flag_failures(tmp_path):
    rows = collect(_multirun(tmp_path))
    assert [r["run"] for r in rows] == ["base=3dgs seed=0", "base=3dgs seed=1", "base=2dgs seed=0",
                                        "base=2dgs seed=1"]
    md, grid = table(rows, keys=("pq",))
    assert grid[1][:2] == ["base=3dgs seed=0", "90.00"]
    assert "failed?" in grid[4][0] and grid[4][1] == "-"


def test_over_seeds_gives_mean_and_sample_std(tmp_path):
    rows = aggregate_seeds(collect(_multirun(tmp_path)))
    by_run = {r["run"]: r for r in rows}
    three = by_run["base=3dgs (n=2)"]
    assert abs(three["metrics"]["test/pq"] - 0.85) < 1e-12
    assert abs(three["std"]["test/pq"] - statistics.stdev([0.9, 0.8])) < 1e-12
    two = by_run["base=2dgs (n=1, 1 failed)"]
    assert two["metrics"]["test/pq"] == 0.70 and two["std"]["test/pq"] == 0.0
    _, grid = table(rows, keys=("pq",))
    assert grid[1][1] == "85.00 ± 7.07"
    assert grid[1][2 + 0] == "150 ± 71"  # the Gaussian count column (first extra)


def test_cli_writes_csv_and_reports_a_missing_folder(tmp_path, capsys):
    root = _multirun(tmp_path)
    assert main([str(root), "--over-seeds"]) == 0
    assert (root / "report.csv").read_text().count("\n") == 3  # header + 2 configurations
    assert main([str(tmp_path / "nope")]) == 2
    assert "not found" in capsys.readouterr().err


def _scenes_multirun(tmp_path):
    """3 rooms x 2 seeds at noise 1, room 7 seed 1 crashed; one extra configuration (noise 2)."""
    root = tmp_path / "scenes"
    pq = {(5, 0): 0.90, (5, 1): 0.80, (6, 0): 0.70, (6, 1): 0.60, (7, 0): 0.40}
    for i, ((room, seed), v) in enumerate(pq.items()):
        _job(root, str(i), ["experiment=robustness_heldout", f"data.synthetic.seed={room}", "logger=none",
                            "data.synthetic.noise_scale=1", f"seed={seed}"],
             {"test/pq": v, "test/panopticrecon/pq": v + 0.05})
    _job(root, "5", ["experiment=robustness_heldout", "data.synthetic.seed=7", "data.synthetic.noise_scale=1",
                     "seed=1"], None)
    _job(root, "6", ["data.synthetic.seed=5", "data.synthetic.noise_scale=2", "seed=0"], {"test/pq": 0.5})
    return root


def test_over_scenes_one_row_per_scene_then_the_mean(tmp_path):
    from psplat.tools.report import over_scenes, scenes_table

    rows = collect(_scenes_multirun(tmp_path))
    tables = over_scenes(rows, keys=("pq",))
    assert [c for c, _, _ in tables] == ["data.synthetic.noise_scale=1", "data.synthetic.noise_scale=2"]
    config, scenes, mean = tables[0]
    assert [s["run"] for s in scenes] == ["data.synthetic.seed=5 (n=2)", "data.synthetic.seed=6 (n=2)",
                                          "data.synthetic.seed=7 (n=1, 1 failed)"]
    # room means 0.85, 0.65, 0.40 -> mean over the scenes (not over the 5 jobs) = 1.9 / 3
    assert mean["metrics"]["test/pq"] == pytest.approx(1.9 / 3) and mean["run"] == "mean (3 scenes)"
    md, grid = scenes_table(config, scenes, mean, keys=("pq",))
    assert md.startswith("protocol: psplat; configuration: data.synthetic.noise_scale=1")
    assert grid[0] == ["scene [psplat]", "PQ"]
    assert grid[1] == ["data.synthetic.seed=5 (n=2)", "85.00 ± 7.07"] and grid[-1] == ["mean (3 scenes)", "63.33"]
    # the same table under another protocol reads its own prefix
    _, scenes, mean = over_scenes(rows, ("pq",), "panopticrecon")[0]
    _, grid = scenes_table("", scenes, mean, ("pq",), "panopticrecon")
    assert grid[0][0] == "scene [panopticrecon]" and grid[-1][1] == "68.33"


def test_over_scenes_cli_and_rescore_from_the_export(tmp_path, capsys):
    import numpy as np

    from psplat.data.classes import ClassInfo, ClassTable
    from psplat.eval import write_export

    root = _scenes_multirun(tmp_path)
    assert main([str(root), "--over-scenes", "--keys", "pq"]) == 0
    out = capsys.readouterr().out
    assert "| scene [psplat]" in out and "| mean (3 scenes)" in out and "| data.synthetic.seed=7 (n=1, 1 failed)" in out
    # A job without panopticrecon keys but with an export: --rescore scores it.  The export is a wall
    # (40 px) and a chair (60 px) predicted as three fragments of 28, 20, 12 px: PQ 2/3 (ScanNet rules,
    # worked in tests/eval/test_protocols.py), so the noise-2 table's only scene reads 66.67.
    classes = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "wall", False), ClassInfo(2, "chair", True)))
    gs = np.array([1] * 40 + [2] * 60).reshape(1, 10, 10)
    gi = np.array([0] * 40 + [1] * 60).reshape(1, 10, 10)
    pi = np.array([0] * 40 + [5] * 28 + [6] * 20 + [7] * 12).reshape(1, 10, 10)
    write_export(root / "6" / "predictions", ["0"], gs, pi, gs, gi, classes)
    assert main([str(root), "--over-scenes", "--keys", "pq", "--protocol", "panopticrecon", "--rescore"]) == 0
    out = capsys.readouterr().out
    assert "re-scored 1 job export(s) under panopticrecon" in out
    assert "protocol: panopticrecon; configuration: data.synthetic.noise_scale=2" in out
    last = out.split("configuration: data.synthetic.noise_scale=2")[1]
    cells = [[c.strip() for c in line.strip().strip("|").split("|")] for line in last.splitlines()
             if line.startswith("| ")]
    assert cells[1:] == [["data.synthetic.seed=5 (n=1)", "66.67"], ["mean (1 scene)", "66.67"]]
