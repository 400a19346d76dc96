from pathlib import Path

import pytest

from psplat.data.synthetic import ensure_synthetic_scene
from tests.data.readers import writers

TINY = {"width": 48, "height": 36, "num_frames": 15, "depth_noise": 0.0}  # noise-free: mm-level guard


@pytest.fixture(scope="session")
def source(tmp_path_factory) -> writers.Source:
    """The tiny synthetic room in the ScanNet layout (psplat's +0.5 pixel-centre K)."""
    root = ensure_synthetic_scene(tmp_path_factory.mktemp("scene_cache"), **TINY)
    return writers.Source(Path(root))


@pytest.fixture(scope="session")
def layouts(source, tmp_path_factory) -> dict:
    """Every layout written once: {kind: (root, data overrides, stem_of)}."""
    base = tmp_path_factory.mktemp("layouts")
    out = {}
    writers.write_panoptic_lifting(source, base / "pl")
    out["panoptic_lifting"] = (base / "pl", {}, str)
    out["colmap"] = (base / "colmap", {}, writers.write_colmap(source, base / "colmap"))
    out["nerfstudio"] = (base / "ns", {}, writers.write_nerfstudio(source, base / "ns"))
    stem = writers.write_scannetpp(source, base / "spp")
    out["scannetpp_iphone"] = (base / "spp", {"sensor": "iphone"}, stem)
    out["scannetpp_dslr"] = (base / "spp", {"sensor": "dslr"}, stem)
    return out
