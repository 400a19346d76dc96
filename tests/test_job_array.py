"""A real job array: a two-job sweep through submitit's local executor (hydra/launcher=local, the
plugin SLURM sweeps use), collected into one table by psplat.tools.report."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("hydra_plugins.hydra_submitit_launcher")


def test_a_two_job_array_runs_and_is_collected(tmp_path):
    sweep = tmp_path / "sweep"
    overrides = ["experiment=fast", "logger=none", "trainer=fast", "trainer.max_steps=8", "trainer.val_every=4",
                 "trainer.checkpoint_every=8", "trainer.progress_bar=false", "trainer.num_threads=1",
                 "data.synthetic.width=48", "data.synthetic.height=36", "data.synthetic.num_frames=15",
                 "data.init.max_points=2000", f"data.cache_dir={tmp_path / 'cache'}", "eval.panel_frames=0"]
    run = subprocess.run([sys.executable, "train.py", "-m", "hydra/launcher=local", *overrides, "seed=0,1",
                          f"hydra.sweep.dir={sweep}", "hydra.sweep.subdir=${hydra.job.num}"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    assert len(list((sweep / ".submitit").glob("*/*_result.pkl"))) == 2  # two jobs of one submitit array
    jobs = sorted(p.parent for p in sweep.glob("*/metrics.json"))
    assert len(jobs) == 2, sorted(p.name for p in sweep.iterdir())
    report = subprocess.run([sys.executable, "-m", "psplat.tools.report", str(sweep), "--over-seeds"],
                            cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert report.returncode == 0, report.stderr[-2000:]
    assert "± " in report.stdout or "±" in report.stdout, report.stdout  # one row: mean ± std over seeds 0, 1
    assert "n=2" in report.stdout or "(2)" in report.stdout or " 2 " in report.stdout, report.stdout
