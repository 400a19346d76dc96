"""psplat.bases.densify overrides gsplat's private DefaultStrategy._grow_gs; pyproject.toml pins
gsplat to the versions checked. This fails loudly when an installed gsplat changes what the
override relies on, instead of densification silently changing."""

import inspect
from importlib.metadata import requires, version

from gsplat.strategy import DefaultStrategy
from packaging.requirements import Requirement

from psplat.bases.densify import Densifier


def test_installed_gsplat_is_within_the_pinned_range():
    pin = next(Requirement(r) for r in requires("psplat") if r.startswith("gsplat"))
    assert pin.specifier, "gsplat must be pinned (its private _grow_gs is overridden)"
    assert version("gsplat") in pin.specifier, f"gsplat {version('gsplat')} is outside {pin.specifier}"


def test_the_overridden_private_method_keeps_its_signature():
    params = list(inspect.signature(DefaultStrategy._grow_gs).parameters)
    assert params == ["self", "params", "optimizers", "state", "step"], params
    strategy = Densifier(max_gaussians=10).strategy
    assert type(strategy)._grow_gs is not DefaultStrategy._grow_gs  # the override is what runs
    assert list(inspect.signature(type(strategy)._grow_gs).parameters) == params
    # what the override reads from the strategy's state before delegating
    for name in ("grow_grad2d", "grow_scale3d", "grow_scale2d", "refine_scale2d_stop_iter"):
        assert hasattr(strategy, name), name
