"""The evaluation's own options (conf/eval/default.yaml), as a small typed object.

`psplat.train.job` builds one from `cfg.eval` and hands only this to `psplat.predict.pipeline`, so the
evaluation never reads (or depends on the shape of) the whole Hydra tree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

FUSIONS = ("query_class", "pixel")  # how panoptic maps are fused (psplat/predict/fusion.py)

PROTOCOLS = ("heldout", "all")


@dataclass(frozen=True)
class EvalConfig:
    #: query_class (one thing class per query, voted in 3D) | pixel (per-pixel argmax); see fusion.py
    fusion: str = "query_class"
    #: PQ ignores classes under this fraction of the pixels in prediction or GT (0 keeps all)
    robust_threshold: float = 0.005
    #: first held-out frames drawn as render-vs-truth panels (panels/, and the logger)
    panel_frames: int = 2
    #: heldout: score the test split (the paper's protocol) | all: every frame (a fitting check)
    protocol: str = "heldout"
    #: [width, height] the ground truth is resized to; None = the scene's own size
    image_size: tuple[int, int] | None = None
    #: thing segments under this fraction of the scored pixels become void (fusion.drop_small_segments);
    #: 0 = off. 0.001 measured on the room x noise ladder: +1 to +8 PQ, no run lower (docs/robustness.md)
    min_segment_frac: float = 0.001
    #: same-class queries that the training pseudo masks put in one segment in more than this share
    #: of the frames where both appear are one object (fusion.merge_split_queries); None = off.
    #: The older rule: only without gaussian_grouping (which replaces it), where 0.7 measured
    #: +0.2 to +5.7 PQ on 8 of 19 ladder runs, none lower (docs/robustness.md)
    merge_split_queries: float | None = None
    #: query_class fusion: a query whose second thing class holds at least this share of its pixels
    #: in the training renders keeps per-pixel classes (fusion.mixed_queries); None = off.
    #: 0.25 measured: +3.7 PQ on 1 of 8 default-schedule runs, 0 on the rest (docs/robustness.md)
    mixed_query_share: float | None = 0.25
    #: split and join queries by how their Gaussians sit in the training pseudo masks: parts put in
    #: one segment in more than this share of their co-seen frames are one object, else two
    #: (psplat.predict.grouping); replaces merge_split_queries when set; None = off.
    #: 0.92 with a 2 px rim measured on the ladder: 2x +4.7 to +6.9 PQ on 4 of 5 runs against 0.8
    #: without (one -0.4), 1x within -1.7 .. +1.1 (docs/robustness.md)
    gaussian_grouping: float | None = 0.92
    #: the grouping reads a Gaussian's pseudo segment only where no other segment lies within this
    #: many pixels (psplat.multiview.co_membership.segment_edges): boundaries a few pixels off otherwise pull one
    #: object's pairs toward the shares of two merged objects; 0 = everywhere
    grouping_edge_px: int = 2
    #: pieces of one class from different queries sharing a segment in more than this share of
    #: their frames are joined (psplat.multiview.co_membership.merge_pieces); None = gaussian_grouping's value.
    #: 0.9: one chair in two queries shares 0.915 over interiors (room 0, 1x: PQ 89.4 -> 90.9)
    grouping_join: float | None = 0.9
    #: a cluster of a query under its min_share whose mean co-membership with every big cluster of
    #: the query is below this is an object of its own (a box a query shares with a chair);
    #: None = such clusters join the big cluster they agree with most (psplat.multiview.co_membership.cluster_query)
    grouping_small_object_affinity: float | None = None
    #: the PanopticRecon++ protocol's variant for the test/panopticrecon/* keys: scannet (a true
    #: positive at IoU > 0.1) | scannetpp (> 0.3); psplat/eval/protocols/panopticrecon.py
    panopticrecon_variant: str = "scannet"

    def __post_init__(self):
        if self.fusion not in FUSIONS:
            raise ValueError(f"eval.fusion must be one of {FUSIONS}, got '{self.fusion}'")
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"eval.protocol must be one of {PROTOCOLS}, got '{self.protocol}'")
        if not 0.0 <= float(self.robust_threshold) < 1.0:
            raise ValueError(f"eval.robust_threshold must be in [0, 1), got {self.robust_threshold}")
        if not 0.0 <= float(self.min_segment_frac) < 1.0:
            raise ValueError(f"eval.min_segment_frac must be in [0, 1), got {self.min_segment_frac}")
        if self.merge_split_queries is not None and not 0.0 <= float(self.merge_split_queries) < 1.0:
            raise ValueError(f"eval.merge_split_queries must be in [0, 1) or null, got {self.merge_split_queries}")
        if self.gaussian_grouping is not None and self.merge_split_queries is not None:
            raise ValueError("eval.merge_split_queries applies only with eval.gaussian_grouping=null (the grouping "
                             "replaces it); set one of them to null")
        if self.gaussian_grouping is not None and not 0.0 < float(self.gaussian_grouping) < 1.0:
            raise ValueError(f"eval.gaussian_grouping must be in (0, 1) or null, got {self.gaussian_grouping}")
        if self.grouping_small_object_affinity is not None and not 0.0 < float(self.grouping_small_object_affinity) <= 1.0:
            raise ValueError("eval.grouping_small_object_affinity must be in (0, 1] or null, got "
                             f"{self.grouping_small_object_affinity}")
        if self.grouping_join is not None and not 0.0 < float(self.grouping_join) < 1.0:
            raise ValueError(f"eval.grouping_join must be in (0, 1) or null, got {self.grouping_join}")
        if int(self.grouping_edge_px) < 0:
            raise ValueError(f"eval.grouping_edge_px must be >= 0, got {self.grouping_edge_px}")
        if self.mixed_query_share is not None and not 0.0 < float(self.mixed_query_share) <= 0.5:
            raise ValueError(f"eval.mixed_query_share must be in (0, 0.5] or null, got {self.mixed_query_share}")
        if self.panopticrecon_variant not in ("scannet", "scannetpp"):
            raise ValueError(f"eval.panopticrecon_variant must be scannet or scannetpp, got '{self.panopticrecon_variant}'")
        if int(self.panel_frames) < 0:
            raise ValueError(f"eval.panel_frames must be >= 0, got {self.panel_frames}")

    @classmethod
    def from_mapping(cls, opts: Mapping[str, Any] | None, image_size=None) -> "EvalConfig":
        """conf/eval options (a dict or DictConfig) + the data's image size -> EvalConfig."""
        opts = dict(opts or {})
        unknown = set(opts) - {"fusion", "robust_threshold", "panel_frames", "protocol", "min_segment_frac",
                            "merge_split_queries", "mixed_query_share", "gaussian_grouping", "grouping_edge_px",
                            "grouping_join", "grouping_small_object_affinity", "panopticrecon_variant"}
        if unknown:
            raise ValueError(f"unknown eval option(s) {sorted(unknown)} (conf/eval/default.yaml)")
        size = tuple(int(v) for v in image_size) if image_size else None
        return cls(**opts, image_size=size)

    def frame_ids(self, scene) -> list[int]:
        """The frames this protocol scores."""
        return list(scene.test_ids) if self.protocol == "heldout" else list(range(scene.num_frames))
