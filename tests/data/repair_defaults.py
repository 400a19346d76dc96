"""The mask repair's options as a run sets them (conf/mask_repair/default.yaml, their one source),
as keyword arguments of each check, for tests that call the checks directly."""

from omegaconf import OmegaConf

from psplat.conf import CONF_DIR
from psplat.mask_repair import MaskRepairConfig

REPAIR = MaskRepairConfig.from_mapping(OmegaConf.to_container(OmegaConf.load(CONF_DIR / "mask_repair" / "default.yaml")))


def split_kwargs(**over) -> dict:
    """split_merged_segments(scene, **split_kwargs(views=4)): the run's options, some overridden."""
    return {"views": REPAIR.segment_split, "depth_tol": REPAIR.vote_depth_tol,
            "threshold": REPAIR.segment_split_threshold,
            "min_apart_views": REPAIR.segment_split_min_apart_views, **over}


def vote_kwargs(**over) -> dict:
    """repair_flipped_segments(scene, **vote_kwargs(views=4))."""
    return {"views": REPAIR.segment_vote, "depth_tol": REPAIR.vote_depth_tol,
            "max_own_share": REPAIR.segment_vote_own_share,
            "min_new_share": REPAIR.segment_vote_new_share, **over}


def view_vote_kwargs(**over) -> dict:
    """vote_pseudo_masks(scene, **view_vote_kwargs(views=3)) (view_vote is off by default: 16 views)."""
    return {"views": REPAIR.view_vote or 16, "depth_tol": REPAIR.vote_depth_tol, **over}
