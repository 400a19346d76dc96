"""Gaussian bases, selected by name (`base=3dgs`); importing this package registers them all."""

from psplat.bases.base import BASES, GaussianBase, GaussianGeometry, ParamInit
from psplat.bases.store import GaussianStore
from psplat.bases import gs2d, gs3d, surfel  # noqa: F401  (registers "2dgs", "3dgs", "surfel")

__all__ = ["BASES", "GaussianBase", "GaussianGeometry", "GaussianStore", "ParamInit"]
