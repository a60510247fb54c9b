"""Every registered component of every kind passes the conformance kit (jppd_core.testing)."""

from __future__ import annotations

import importlib.util

import pytest

from jppd_core.interfaces import COMPONENT_KINDS
from jppd_core.registry import Registry
from jppd_core.testing import check_component, make_context

REGISTRY = Registry.load()
CASES = [(kind, name) for kind in COMPONENT_KINDS for name in REGISTRY.names(kind)]
# Components that need a core module still being written are checked once it exists.
NEEDS = {("planner", "orca"): "jppd_core.sim.orca"}


def test_builtin_plugin_loaded() -> None:
    assert "builtin" in REGISTRY.loaded, REGISTRY.failed
    assert "builtin" not in REGISTRY.failed


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
@pytest.mark.parametrize(("kind", "name"), CASES, ids=[f"{k}:{n}" for k, n in CASES])
def test_component_conforms(kind: str, name: str, kinematics: str) -> None:
    module = NEEDS.get((kind, name))
    if module is not None and importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} does not exist yet")
    check_component(kind, REGISTRY.info(kind, name), make_context(kinematics))
