"""Scoring only: label maps in, metrics out (rendering and fusion live in `psplat.predict`).

- `config`: the `EvalConfig` that `psplat.predict.pipeline` (the run's evaluation after training) reads;
- `metrics`: PQ^scene, mIoU/mAcc, mCov/mWCov (definitions in docs/metrics.md);
- `protocols`: the named scoring protocols (psplat, panoptic_lifting, panopticrecon) over one set of maps;
- `export` / `cli`: the prediction export and its re-evaluation without retraining;
- `table`: the one Markdown formatter of metric tables.
The pipeline is imported on its own (`psplat.predict.pipeline`): importing this package does not
import the training code.
"""

from .config import EvalConfig
from .export import read_export, write_export
from .metrics import METRIC_KEYS, PQ_KEYS, evaluate_panoptic, instance_coverage, panoptic_quality, semantic_metrics
from .protocols import PROTOCOLS, LabelMap, PanopticReconTally, panopticrecon_metrics
from .protocols import score as score_protocol
from .table import format_metric_table, format_protocol_table, format_summary

__all__ = ["METRIC_KEYS", "PQ_KEYS", "PROTOCOLS", "EvalConfig", "LabelMap", "PanopticReconTally", "evaluate_panoptic",
           "format_metric_table", "format_protocol_table", "format_summary", "instance_coverage",
           "panoptic_quality", "panopticrecon_metrics", "read_export", "score_protocol", "semantic_metrics",
           "write_export"]
