import pytest

from tests.reliability.scenes import build_scene


@pytest.fixture
def scene(tmp_path):
    """A fresh, valid tiny scene (no splits.json) to break."""
    return build_scene(tmp_path / "scene")
