"""psplat.tools.report on a hand-made multirun folder: rows, a failed job, and seed aggregation."""

import json
import statistics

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
