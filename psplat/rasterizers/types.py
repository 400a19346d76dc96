"""Backend-neutral rasterizer interface.

Projection is split from compositing on purpose: heads compute per-Gaussian channels only for
the Gaussians a camera sees (``Projection.ids``), and several channel sets (RGB, semantic,
instance) are rendered from one Projection.  Backends therefore cache their discrete
tile/fragment data in ``Projection.cache`` so it is built once per Projection.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from torch import Tensor

from psplat.core.cameras import Camera


@dataclass
class Projection:
    """The M primitives (of N inputs) visible in one camera, projected to its image plane.

    Primitive-neutral: what every backend and caller uses (densification reads means2d /
    radii / ids).  Each primitive's rasterizer adds its own payload in a subclass
    (EWAProjection: conics; torch_2dgs.Projection2D: ray-splat parameters and normals).
    """

    ids: Tensor  # [M] long: indices into the N input Gaussians
    means2d: Tensor  # [M, 2] pixel coords, differentiable (callers may .retain_grad() it)
    depths: Tensor  # [M] camera-space z
    radii: Tensor  # [M, 2] int32 pixel half-extents in x and y
    opacities: Tensor  # [M] in [0, 1]
    camera: Camera
    # Backend-private, discrete (no-grad) data derived from the fields above, e.g. the
    # depth-sorted tile intersections.  Keyed by backend so backends never collide.
    cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def num_visible(self) -> int:
        return int(self.ids.shape[0])


@dataclass
class EWAProjection(Projection):
    """Projection of 3DGS ellipsoids (EWA splatting): plus each footprint's conic."""

    # [M, 3] inverse 2D covariance (a, b, c) of [[a, b], [b, c]]
    conics: Tensor = field(kw_only=True)


def check_render_inputs(proj: Projection, channels: Tensor, owner: str,
                        projection_type: type | None = None) -> None:
    """The render() contract shared by backends: proj made by this backend's project() (when a
    backend has its own Projection type) and channels [M, C] aligned with proj.ids."""
    if projection_type is not None and not isinstance(proj, projection_type):
        raise TypeError(f"{owner}.render needs the {projection_type.__name__} made by its own "
                        f"project(), got {type(proj).__name__}")
    if channels.ndim != 2 or channels.shape[0] != proj.num_visible:
        raise ValueError(f"channels must be [M={proj.num_visible}, C], got {tuple(channels.shape)}")


@dataclass
class RenderOutput:
    """Per-pixel maps of one render.  Primitive-specific outputs come in subclasses (e.g.
    torch_2dgs.RenderOutput2D: normals, distortion).

    Frame convention for every per-pixel or per-primitive *normal* in psplat (rasterizer
    outputs, base channels such as the surfel normals, the maps the losses read): the
    **camera frame** of the rendered view (OpenCV: x right, y down, z forward), oriented to
    face the camera (n . p_cam < 0); rotate with the camera's c2w rotation for world normals
    (torch_2dgs.normals_to_world).
    """

    channels: Tensor  # [H, W, C] alpha-blended channels (not alpha-normalised), + (1-alpha)*bg
    depth: Tensor  # [H, W] expected depth sum(w_i z_i) / max(alpha, 1e-10)
    alpha: Tensor  # [H, W] accumulated opacity sum(w_i)


@runtime_checkable
class Rasterizer(Protocol):
    primitives: frozenset[str]  # e.g. frozenset({"3dgs"})

    def project(self, means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor,
                camera: Camera) -> Projection:
        """means [N, 3] world, quats [N, 4] wxyz (any norm), scales [N, 3] > 0,
        opacities [N] in [0, 1]."""
        ...

    def render(self, proj: Projection, channels: Tensor,
               background: Tensor | None = None) -> RenderOutput:
        """channels [M, C] aligned with proj.ids (any C); background [C] or None."""
        ...
