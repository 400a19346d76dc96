"""Scene data: ScanNet-layout reader/writer, the synthetic scene, pseudo masks, RGB-D geometry."""

from psplat.core.geometry import backproject_frames, depth_to_normals, pixel_rays
from psplat.data import synthetic
from psplat.data.classes import ClassInfo, ClassTable
from psplat.data.pseudo_masks import PseudoMaskNoise, make_pseudo_masks
from psplat.data.scene_reader import SceneData, SceneFormatError, default_split, load_ground_truth, load_scene

_SYNTHETIC = ("SyntheticSceneConfig", "ensure_synthetic_scene", "generate_scene")


def __getattr__(name):
    # Lazy so `python -m psplat.data.synthetic` does not find the module half-imported by the
    # package (runpy warns), and readers of real scenes never load the generator.
    if name in _SYNTHETIC:
        return getattr(synthetic, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "ClassInfo", "ClassTable",
    "SceneData", "SceneFormatError", "load_scene", "load_ground_truth", "default_split",
    "SyntheticSceneConfig", "ensure_synthetic_scene", "generate_scene",
    "PseudoMaskNoise", "make_pseudo_masks",
    "backproject_frames", "depth_to_normals", "pixel_rays",
]
