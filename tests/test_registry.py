"""The registry: loading policy, name conflicts, misspelled hooks, broken plugins, messages."""

from __future__ import annotations

import logging
import sys
import textwrap
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from jppd_core import registry as registry_module
from jppd_core.config import ComponentSpec
from jppd_core.errors import RegistryError
from jppd_core.hookspecs import ComponentInfo, hookimpl
from jppd_core.interfaces import Planner, Tracker
from jppd_core.registry import Registry, default_registry
from jppd_core.testing import make_context
from jppd_core.types import Command, Plan


class DummyPlanner(Planner):
    def __init__(self, context: Any, params: dict[str, Any] | None = None):
        super().__init__(context)
        self.params = params or {}

    def _plan(self, observation: Any, tracks: Any, forecast: Any) -> Plan:
        return Plan(observation.stamp, np.zeros((1, 2)), 0.1, Command.stop())


def planner_info(name: str, params: type | None = None) -> ComponentInfo:
    return ComponentInfo(name, "planner", lambda p, c: DummyPlanner(c, p), f"dummy {name}", params)


def plugin(**hooks: Any) -> SimpleNamespace:
    """A plugin object whose attributes are @hookimpl functions returning the given records."""
    ns = SimpleNamespace()
    for hook, records in hooks.items():
        def impl(records: Any = records) -> Any:
            return records() if callable(records) else records
        impl.__name__ = hook
        setattr(ns, hook, hookimpl(impl))
    return ns


@pytest.fixture(autouse=True)
def clean_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(registry_module.ENV_ALLOW, raising=False)
    monkeypatch.delenv(registry_module.ENV_BLOCK, raising=False)


@pytest.fixture
def ctx() -> Any:
    return make_context()


# --------------------------------------------------------------------------- fake entry points
MODULES = {
    "jppd_test_good_plugin": """
        import numpy as np
        from jppd_core.hookspecs import ComponentInfo, hookimpl
        from jppd_core.interfaces import Planner
        from jppd_core.types import Command, Plan

        class GoodPlanner(Planner):
            def _plan(self, observation, tracks, forecast):
                return Plan(observation.stamp, np.zeros((1, 2)), 0.1, Command.stop())

        @hookimpl
        def jppd_register_planners():
            return [ComponentInfo("good_planner", "planner", lambda p, c: GoodPlanner(c), "good")]
    """,
    "jppd_test_raising_plugin": """
        raise RuntimeError("boom at import")
    """,
    "jppd_test_typo_plugin": """
        from jppd_core.hookspecs import hookimpl

        @hookimpl
        def jppd_register_planner():
            return []
    """,
    "jppd_test_exit_plugin": """
        import sys
        sys.exit(3)
    """,
}


@pytest.fixture
def fake_entry_points(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Install fake plugin modules and make the registry see the given entry points (plus builtin)."""
    for name, source in MODULES.items():
        (tmp_path / f"{name}.py").write_text(textwrap.dedent(source))
    monkeypatch.syspath_prepend(str(tmp_path))
    real = [ep for ep in metadata.entry_points(group="jppd") if ep.name == "builtin"]

    def install(**eps: str) -> None:
        fakes = [metadata.EntryPoint(name, value, "jppd") for name, value in eps.items()]
        found = sorted(real + fakes, key=lambda e: e.name)
        monkeypatch.setattr(registry_module, "_discover_entry_points", lambda: found)

    yield install
    for name in MODULES:
        sys.modules.pop(name, None)


# ------------------------------------------------------------------------------------- tests
def test_unknown_name_says_did_you_mean_and_lists_what_exists(ctx: Any) -> None:
    reg = Registry.load(entry_points=False)
    with pytest.raises(RegistryError) as err:
        reg.create("planner", ComponentSpec(type="orka"), ctx)
    text = str(err.value)
    assert "stack.planner.type: unknown planner 'orka'" in text
    assert "Did you mean 'orca'?" in text
    assert "orca, straight" in text


def test_unknown_name_of_another_kind_is_named(ctx: Any) -> None:
    reg = Registry.load(entry_points=False)
    with pytest.raises(RegistryError, match="'orca' is a registered planner, not a tracker"):
        reg.info("tracker", "orca")
    with pytest.raises(RegistryError, match="unknown component kind 'planer'.*'planner'"):
        reg.names("planer")


def test_conflicting_names_name_both_providers() -> None:
    reg = Registry()
    reg.register_plugin(plugin(jppd_register_planners=[planner_info("twin")]), "alpha")
    with pytest.raises(RegistryError) as err:
        reg.register_plugin(plugin(jppd_register_planners=[planner_info("twin")]), "beta")
    assert "planner 'twin' is provided by two plugins: 'alpha'" in str(err.value)
    assert "'beta'" in str(err.value)
    assert reg.providers("planner") == {"twin": "alpha"}  # the loser is not half-registered
    assert "beta" not in reg.loaded


def test_conflict_with_a_builtin_name() -> None:
    reg = Registry.load(entry_points=False)
    with pytest.raises(RegistryError, match="'builtin'.*'mine'"):
        reg.register_plugin(plugin(jppd_register_planners=[planner_info("orca")]), "mine")


def test_same_name_twice_in_one_plugin() -> None:
    with pytest.raises(RegistryError, match="registers planner 'x' twice"):
        Registry().register_plugin(plugin(jppd_register_planners=[planner_info("x"), planner_info("x")]), "p")


def test_two_plugins_with_one_name() -> None:
    reg = Registry()
    reg.register_plugin(plugin(jppd_register_planners=[planner_info("a")]), "same")
    with pytest.raises(RegistryError, match="two plugins are named 'same'"):
        reg.register_plugin(plugin(jppd_register_planners=[planner_info("b")]), "same")


def test_check_pending_catches_a_misspelled_hookimpl() -> None:
    reg = Registry()
    with pytest.raises(RegistryError) as err:
        reg.register_plugin(plugin(jppd_register_planner=[planner_info("x")]), "typo")
    text = str(err.value)
    assert "plugin 'typo' implements unknown hook(s): jppd_register_planner" in text
    assert "Did you mean 'jppd_register_planners'?" in text
    assert "typo" not in reg.loaded and not reg.plugin_manager.has_plugin("typo")
    reg.register_plugin(plugin(jppd_register_planners=[planner_info("x")]), "fixed")  # still usable
    assert reg.names("planner") == ["x"]


def test_misspelled_hookimpl_in_an_entry_point_fails_load(fake_entry_points: Any) -> None:
    fake_entry_points(typo="jppd_test_typo_plugin")
    with pytest.raises(RegistryError, match="plugin 'typo' implements unknown hook"):
        Registry.load()


def test_unmarked_hook_function_warns(caplog: pytest.LogCaptureFixture) -> None:
    reg = Registry()
    ns = SimpleNamespace(jppd_register_planners=lambda: [planner_info("x")])
    with caplog.at_level(logging.WARNING, logger="jppd.registry"):
        reg.register_plugin(ns, "nomark")
    assert "not marked @hookimpl" in caplog.text
    assert reg.names("planner") == []


def test_failed_import_is_reported_by_name_and_others_load(
    fake_entry_points: Any, caplog: pytest.LogCaptureFixture
) -> None:
    fake_entry_points(
        good="jppd_test_good_plugin",
        missing="jppd_test_no_such_module",
        raising="jppd_test_raising_plugin",
        exits="jppd_test_exit_plugin",
    )
    with caplog.at_level(logging.WARNING, logger="jppd.registry"):
        reg = Registry.load()
    assert sorted(reg.failed) == ["exits", "missing", "raising"]
    assert "ModuleNotFoundError" in reg.failed["missing"]
    assert "RuntimeError: boom at import" in reg.failed["raising"]
    assert "SystemExit" in reg.failed["exits"]
    assert "good_planner" in reg.names("planner") and "orca" in reg.names("planner")
    assert reg.providers("planner")["good_planner"] == "good"
    for name in ("missing", "raising", "exits"):
        assert f"plugin '{name}' failed to load" in caplog.text
    # and an unknown-name error mentions what failed
    with pytest.raises(RegistryError, match="Plugin 'raising' failed to load"):
        reg.info("planner", "raising_planner")


def test_allow_and_block_lists(fake_entry_points: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_entry_points(good="jppd_test_good_plugin", raising="jppd_test_raising_plugin")
    reg = Registry.load(allow=["good"])
    assert "good_planner" in reg.names("planner")
    assert reg.failed == {} and "raising" in reg.skipped  # never imported
    assert "jppd_test_raising_plugin" not in sys.modules

    reg = Registry.load(block=["good", "raising"])
    assert "good_planner" not in reg.names("planner") and set(reg.skipped) == {"good", "raising"}
    assert "orca" in reg.names("planner")  # built-in always loads

    reg = Registry.load(allow=["good"], block=["good"])  # block wins
    assert "good_planner" not in reg.names("planner")

    reg = Registry.load(allow=[])
    assert reg.names("planner") == ["orca", "straight"]

    reg = Registry.load(entry_points=False)
    assert reg.names("planner") == ["orca", "straight"] and reg.skipped == {}


def test_environment_allow_and_block(fake_entry_points: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_entry_points(good="jppd_test_good_plugin", raising="jppd_test_raising_plugin")
    monkeypatch.setenv("JPPD_PLUGINS_BLOCK", "raising, other")
    reg = Registry.load()
    assert "good_planner" in reg.names("planner") and "raising" in reg.skipped and not reg.failed

    monkeypatch.delenv("JPPD_PLUGINS_BLOCK")
    monkeypatch.setenv("JPPD_PLUGINS_ALLOW", "good")
    reg = Registry.load()
    assert "good_planner" in reg.names("planner") and "raising" in reg.skipped

    reg = Registry.load(allow=["raising"])  # argument and variable: must be in both
    assert set(reg.skipped) == {"good", "raising"}

    monkeypatch.setenv("JPPD_PLUGINS_ALLOW", "")  # set but empty: no third-party plugin
    reg = Registry.load()
    assert set(reg.skipped) == {"good", "raising"}


def test_builtin_cannot_be_blocked(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="jppd.registry"):
        reg = Registry.load(block=["builtin"])
    assert "orca" in reg.names("planner")
    assert "cannot be blocked" in caplog.text


def test_allowed_but_missing_plugin_warns(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="jppd.registry"):
        Registry.load(allow=["not_installed_anywhere"])
    assert "allowed plugin 'not_installed_anywhere' is not installed" in caplog.text


def test_builtin_loads_by_module_without_entry_points(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(registry_module, "_discover_entry_points", lambda: [])
    reg = Registry.load()
    assert "orca" in reg.names("planner")
    assert "entry points were not found" in reg.loaded["builtin"]


def test_params_typo_is_reported_with_its_key_path(ctx: Any) -> None:
    reg = Registry.load(entry_points=False)
    with pytest.raises(RegistryError) as err:
        reg.create("planner", ComponentSpec(type="straight", params={"sped": 0.5}), ctx)
    text = str(err.value)
    assert "stack.planner.params.sped: unknown parameter of planner 'straight'" in text
    assert "Did you mean 'speed'?" in text and "Expected one of: speed, decel" in text

    with pytest.raises(RegistryError, match=r"stack\.planner\.params\.speed: .*found 'fast'"):
        reg.create("planner", ComponentSpec(type="straight", params={"speed": "fast"}), ctx)
    with pytest.raises(RegistryError, match=r"stack\.planner\.params\.responsibility: .*less than or equal to 1"):
        reg.create("planner", ComponentSpec(type="orca", params={"responsibility": 2.0}), ctx)
    with pytest.raises(RegistryError, match=r"suite\.arms\[1\]\.planner\.params\.sped"):
        reg.create("planner", ComponentSpec(type="straight", params={"sped": 0.5}), ctx,
                   key_path="suite.arms[1].planner")
    with pytest.raises(RegistryError, match=r"stack\.tracker\.params\.position_std: .*valid number.*found True"):
        reg.create("tracker", ComponentSpec(type="ground_truth", params={"position_std": True}), ctx)


def test_valid_params_reach_the_component_with_defaults(ctx: Any) -> None:
    reg = Registry.load(entry_points=False)
    planner = reg.create("planner", ComponentSpec(type="orca", params={"time_horizon": 3}), ctx)
    assert planner.params.time_horizon == 3.0 and planner.params.responsibility == 0.5
    assert isinstance(reg.create("planner", "straight", ctx), Planner)  # a bare name works too


def test_dataclass_params_are_validated(ctx: Any) -> None:
    @dataclass(frozen=True)
    class Params:
        gain: float = 1.0

    seen = {}

    def factory(params: dict[str, Any], context: Any) -> DummyPlanner:
        seen.update(params)
        return DummyPlanner(context, params)

    reg = Registry()
    reg.register_plugin(plugin(jppd_register_planners=[ComponentInfo("dc", "planner", factory, "d", Params)]), "p")
    reg.create("planner", ComponentSpec(type="dc"), ctx)
    assert seen == {"gain": 1.0}
    with pytest.raises(RegistryError, match=r"stack\.planner\.params\.gian: .*Did you mean 'gain'"):
        reg.create("planner", ComponentSpec(type="dc", params={"gian": 2}), ctx)


def test_created_object_must_be_of_the_kind_base_class(ctx: Any) -> None:
    reg = Registry()
    wrong = ComponentInfo("liar", "tracker", lambda p, c: DummyPlanner(c), "returns a planner")
    reg.register_plugin(plugin(jppd_register_trackers=[wrong]), "p")
    with pytest.raises(RegistryError, match="returned DummyPlanner, which is not a jppd_core.interfaces.Tracker"):
        reg.create("tracker", "liar", ctx)


def test_factory_failure_names_component_and_plugin(ctx: Any) -> None:
    def factory(params: dict[str, Any], context: Any) -> Tracker:
        raise ImportError("needs filterpy: pip install filterpy")

    reg = Registry()
    reg.register_plugin(plugin(jppd_register_trackers=[ComponentInfo("kf", "tracker", factory, "k")]), "p")
    with pytest.raises(RegistryError, match=r"stack\.tracker: building tracker 'kf' \(plugin 'p'\) raised ImportError"):
        reg.create("tracker", "kf", ctx)


@pytest.mark.parametrize(
    ("hooks", "why"),
    [
        ({"jppd_register_planners": {"not": "a list"}}, "returned dict"),
        ({"jppd_register_planners": ["a string"]}, "expected ComponentInfo records"),
        ({"jppd_register_trackers": [planner_info("x")]}, "kind 'planner' returned by jppd_register_trackers"),
        ({"jppd_register_planners": [planner_info("Bad-Name")]}, "is not lowercase"),
        ({"jppd_register_planners": lambda: 1 / 0}, "raised ZeroDivisionError"),
    ],
)
def test_malformed_records_or_raising_hooks_are_recorded_as_failed(hooks: dict[str, Any], why: str) -> None:
    reg = Registry.load(entry_points=False)
    reg.register_plugin(plugin(**hooks), "bad")
    assert why in reg.failed["bad"]
    assert "bad" not in reg.loaded and not reg.plugin_manager.has_plugin("bad")
    assert reg.names("planner") == ["orca", "straight"]


def test_registries_share_no_state() -> None:
    a, b = Registry(), default_registry()
    a.register_plugin(plugin(jppd_register_planners=[planner_info("only_in_a")]), "p")
    assert "only_in_a" not in b.names("planner")
    assert "only_in_a" not in Registry.load().names("planner")
    assert a.names("planner") == ["only_in_a"]


def test_unregister_removes_components() -> None:
    reg = Registry()
    reg.register_plugin(plugin(jppd_register_planners=[planner_info("x")]), "p")
    reg.unregister_plugin("p")
    assert reg.names("planner") == [] and "p" not in reg.loaded
    with pytest.raises(RegistryError, match="no plugin named 'p'"):
        reg.unregister_plugin("p")


def test_entries_and_providers_of_the_builtin_plugin() -> None:
    reg = Registry.load(entry_points=False)
    assert {(e.kind, e.name) for e in reg.entries()} == {
        ("tracker", "ground_truth"), ("predictor", "constant_velocity"), ("planner", "orca"),
        ("planner", "straight"), ("guidance", "none"), ("safety_filter", "passthrough"),
    }
    assert set(reg.providers("planner").values()) == {"builtin"}
    assert "distribution jppd" in reg.loaded["builtin"]
