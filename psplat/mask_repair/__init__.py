"""Repair of the training pseudo masks before training, from the other views (needs depth).

Four checks, run in this order by `repair(scene, cfg.mask_repair)`, each on the training frames
only (test frames' masks never reach training), each switched off by setting its key to null:

- `depth_check` (mask_repair.depth_tol): pixels off their segment's local depth -> void;
- `segment_vote` (mask_repair.segment_vote): whole segments the other views contradict -> the
  class those views vote for;
- `segment_split` (mask_repair.segment_split): merged thing segments the other views hold apart
  -> one id per part;
- `view_vote` (mask_repair.view_vote): every pixel -> the majority label of the views that see
  its 3D point.

Options: conf/mask_repair/default.yaml (the one place they are set; `mask_repair=none` turns
every check off), read into `MaskRepairConfig`. docs/data.md describes each check.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields
from typing import Any, Mapping

from psplat.core.options import check_keys
from psplat.mask_repair import segment_split as _split
from psplat.mask_repair import segment_vote as _vote
from psplat.mask_repair.depth_check import void_depth_outliers
from psplat.mask_repair.view_vote import vote_pseudo_masks

log = logging.getLogger("psplat")


@dataclass(frozen=True)
class MaskRepairConfig:
    """conf/mask_repair options (documented there); no defaults here: the yaml is their one source."""

    depth_tol: float | None
    depth_window: int
    segment_vote: int | None
    segment_vote_own_share: float
    segment_vote_new_share: float
    segment_split: int | None
    segment_split_threshold: float
    segment_split_min_apart_views: int | None
    view_vote: int | None
    vote_depth_tol: float

    @classmethod
    def from_mapping(cls, opts: Mapping[str, Any] | None) -> "MaskRepairConfig":
        """conf/mask_repair node -> config; unknown or missing keys and mistyped values name the key."""
        opts = dict(opts or {})
        names = check_keys(cls, opts, "mask_repair", "conf/mask_repair/default.yaml")
        kinds = {f.name: f.type for f in fields(cls)}
        return cls(**{n: _typed(n, opts[n], kinds[n]) for n in names})

    @classmethod
    def off(cls) -> "MaskRepairConfig":
        """Every check off (what conf/mask_repair/none.yaml says)."""
        return cls(None, 21, None, 0.25, 0.5, None, 0.9, 2, None, 0.03)


def _typed(key: str, value, kind: str):
    """mask_repair.<key> as an int or a float (None where the type allows it), or a ValueError
    that names the key (not int()'s own)."""
    nullable = "None" in kind
    if value is None:
        if nullable:
            return None
        raise ValueError(f"mask_repair.{key} cannot be null")
    want_int = kind.startswith("int")
    try:
        out = int(value) if want_int else float(value)
    except (TypeError, ValueError):
        raise ValueError(f"mask_repair.{key} must be a{'n integer' if want_int else ' number'}, got {value!r}") from None
    if want_int and (isinstance(value, bool) or out != value):
        raise ValueError(f"mask_repair.{key} must be an integer, got {value!r}")
    return out


def repair(scene, cfg: MaskRepairConfig | Mapping | None) -> dict[str, dict]:
    """Run the checks `cfg` switches on over the scene's training pseudo masks (in place).

    -> {check: what it changed}. A scene without depth skips every check (they project pixels
    with sensor depth), and the log says so.
    """
    if not isinstance(cfg, MaskRepairConfig):
        cfg = MaskRepairConfig.from_mapping(cfg)
    wanted = {"depth_tol": cfg.depth_tol, "segment_vote": cfg.segment_vote,
              "segment_split": cfg.segment_split, "view_vote": cfg.view_vote}
    if not scene.has_depth:
        for key, value in wanted.items():
            if value is not None:
                log.info("mask_repair.%s=%s: the scene has no depth, not run", key, value)
        return {}
    done: dict[str, dict] = {}
    if cfg.depth_tol is not None:  # pseudo-mask pixels off their segment's depth -> void
        share = void_depth_outliers(scene, cfg.depth_tol, cfg.depth_window)
        log.info("mask_repair.depth_tol=%g: %.2f%% of the pseudo-labelled pixels voided (depth off their segment)",
                 cfg.depth_tol, 100 * share)
        done["depth_check"] = {"voided": share}
    if cfg.segment_vote is not None:  # whole pseudo segments the other views contradict -> their class
        got = _vote.repair_flipped_segments(scene, cfg.segment_vote, cfg.vote_depth_tol,
                                            max_own_share=cfg.segment_vote_own_share,
                                            min_new_share=cfg.segment_vote_new_share, progress=True)
        log.info("mask_repair.segment_vote=%s: %d pseudo segments relabelled by the other views "
                 "(%.2f%% of the training pixels)", cfg.segment_vote, got["segments"], 100 * got["pixels"])
        done["segment_vote"] = got
    if cfg.segment_split is not None:  # merged thing segments the other views hold apart -> one id per part
        got = _split.split_merged_segments(scene, cfg.segment_split, cfg.vote_depth_tol,
                                           threshold=cfg.segment_split_threshold,
                                           min_apart_views=cfg.segment_split_min_apart_views, progress=True)
        log.info("mask_repair.segment_split=%s: %d merged pseudo segments split into %d more "
                 "(%.2f%% of the training pixels)", cfg.segment_split, got["segments"], got["pieces"],
                 100 * got["pixels"])
        done["segment_split"] = got
    if cfg.view_vote is not None:  # training pseudo labels -> the majority over the views that see each point
        got = vote_pseudo_masks(scene, cfg.view_vote, cfg.vote_depth_tol, progress=True)
        log.info("mask_repair.view_vote=%s: %.2f%% of the training pixels relabelled by the views' vote "
                 "(%.2f%% void ones filled)", cfg.view_vote, 100 * got["relabelled"], 100 * got["filled"])
        done["view_vote"] = got
    return done


__all__ = ["MaskRepairConfig", "repair"]
