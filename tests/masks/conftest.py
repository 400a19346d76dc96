import shutil
from pathlib import Path

import pytest

pytest.importorskip("transformers", reason="the masks extra: pip install -e '.[masks]'")

from psplat.data import ensure_synthetic_scene  # noqa: E402
from psplat.data.classes import ClassTable  # noqa: E402
from tests.masks.tiny_models import save_grounded_sam, save_mask2former  # noqa: E402

SCENE = dict(width=48, height=36, num_frames=10)


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory) -> Path:
    return ensure_synthetic_scene(tmp_path_factory.mktemp("scene_cache"), **SCENE)


@pytest.fixture
def raw_scene(synthetic_root, tmp_path) -> Path:
    """The synthetic scene as a raw scan: colour, depth, poses, ground truth; no pseudo masks."""
    root = tmp_path / "scene"
    shutil.copytree(synthetic_root, root)
    for d in ("pseudo_semantic", "pseudo_instance"):
        shutil.rmtree(root / d)
    return root


@pytest.fixture(scope="session")
def grounded_sam_dir(synthetic_root, tmp_path_factory) -> Path:
    """Tiny models whose tokenizer knows the words of the scene's classes and of scannet21."""
    names = ClassTable.load(synthetic_root / "classes.json").names[1:]
    words = sorted({w for n in names + ["refrigerator", "television", "tv", "shelf"] for w in n.split()})
    return save_grounded_sam(tmp_path_factory.mktemp("gsam"), words)


@pytest.fixture(scope="session")
def mask2former_dir(tmp_path_factory) -> Path:
    return save_mask2former(tmp_path_factory.mktemp("m2f"))
