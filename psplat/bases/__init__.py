"""Gaussian bases. A base is chosen by config (`base=3dgs`: conf/base/3dgs.yaml names its class in
`base.params._target_`); nothing here lists them (docs/extending.md)."""

from psplat.bases.base import GaussianBase, GaussianGeometry, ParamInit
from psplat.bases.gs2d import Gaussian2D
from psplat.bases.gs3d import Gaussian3D
from psplat.bases.store import GaussianStore
from psplat.bases.surfel import GaussianSurfel

__all__ = ["GaussianBase", "GaussianGeometry", "GaussianStore", "ParamInit", "Gaussian3D", "Gaussian2D",
           "GaussianSurfel"]
