"""SH degree by layout: 3 for the real-data readers' configs, 0 (the view-independent model) for
the embedded synthetic room, and an explicit `base.params.sh_degree` always wins."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from psplat.train.job import build_base

CONF = Path(__file__).resolve().parents[1] / "conf"


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


@pytest.mark.parametrize("layout", ["colmap", "nerfstudio", "panoptic_lifting", "scannet", "scannetpp"])
@pytest.mark.parametrize("base", ["3dgs", "2dgs", "surfel"])
def test_real_data_layouts_default_to_sh_degree_3(layout, base):
    cfg = _cfg(f"data={layout}", f"base={base}", "data.root=/nonexistent")
    assert cfg.base.params.sh_degree == 3
    assert build_base(cfg).sh_degree == 3


@pytest.mark.parametrize("base", ["3dgs", "2dgs", "surfel"])
def test_the_synthetic_room_stays_view_independent(base):
    assert _cfg(f"base={base}").base.params.sh_degree == 0
    assert build_base(_cfg(f"base={base}")).sh_degree == 0


def test_an_explicit_degree_wins():
    assert _cfg("data=scannet", "data.root=/x", "base.params.sh_degree=1").base.params.sh_degree == 1
    assert _cfg("base.params.sh_degree=2").base.params.sh_degree == 2
    assert _cfg("data=colmap", "data.root=/x", "data.sh_degree=0").base.params.sh_degree == 0
