"""Evaluation: scene-level PQ/SQ/RQ, mIoU/mAcc, mCov/mWCov, export and re-evaluation CLI."""

from .export import read_export, write_export
from .metrics import (METRIC_KEYS, PQ_KEYS, evaluate_panoptic, instance_coverage, panoptic_quality,
                      semantic_metrics)
from .table import format_metric_table

__all__ = ["METRIC_KEYS", "PQ_KEYS", "evaluate_panoptic", "format_metric_table", "instance_coverage",
           "panoptic_quality", "read_export", "semantic_metrics", "write_export"]
