"""Evaluation, the only package for it: render held-out views -> fuse -> score -> export.

- `pipeline`: the run's evaluation after training (`evaluate_run`), driven by an `EvalConfig`;
- `fusion`: semantic + instance maps -> panoptic labels;
- `metrics`: PQ^scene, mIoU/mAcc, mCov/mWCov (definitions in docs/metrics.md);
- `export` / `cli`: the prediction export and its re-evaluation without retraining;
- `table`: the one Markdown formatter of metric tables.
The pipeline is imported on its own (`psplat.predict.pipeline`): importing this package does not
import the training code.
"""

from .config import EvalConfig
from .export import read_export, write_export
from .metrics import METRIC_KEYS, PQ_KEYS, evaluate_panoptic, instance_coverage, panoptic_quality, semantic_metrics
from .table import format_metric_table, format_summary

__all__ = ["METRIC_KEYS", "PQ_KEYS", "EvalConfig", "evaluate_panoptic", "format_metric_table",
           "format_summary", "instance_coverage", "panoptic_quality", "read_export", "semantic_metrics",
           "write_export"]
