"""The run's record names every third-party plugin provider loaded (SAFETY.md rule 8; issue 20 item 10)."""

from __future__ import annotations

import json
import sys
import textwrap
from importlib import metadata
from pathlib import Path

import pytest

from jppd_core import registry as registry_module
from jppd_core.cli import main

ROOT = Path(__file__).resolve().parents[1]
PLAZA = str(ROOT / "scenarios" / "plaza_crossing.yaml")
ACME = """
from jppd_builtin.straight import StraightParams, StraightPlanner
from jppd_core.hookspecs import ComponentInfo, hookimpl


@hookimpl
def jppd_register_planners():
    return [ComponentInfo("acme_straight", "planner", StraightPlanner.from_params, "ACME's straight line.",
                          StraightParams)]
"""


@pytest.fixture
def acme(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A third-party plugin ``acme`` (entry point acme = acme_nav) beside the installed ones."""
    (tmp_path / "acme_nav.py").write_text(textwrap.dedent(ACME))
    monkeypatch.syspath_prepend(str(tmp_path))
    found = sorted([*metadata.entry_points(group="jppd"), metadata.EntryPoint("acme", "acme_nav", "jppd")],
                   key=lambda e: (e.name, e.value))
    monkeypatch.setattr(registry_module, "_discover_entry_points", lambda: found)
    yield
    sys.modules.pop("acme_nav", None)


def _third_party(run_json: Path) -> dict:
    return json.loads(run_json.read_text())["sessions"][-1]["plugins"]["third_party"]


def test_jppd_run_names_the_third_party_plugins_it_loaded(acme, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["run", PLAZA, "--planner", "straight", "--set", "episode.time_limit=1", "--out", str(out)]) == 0
    assert _third_party(out / "run.json") == {
        "acme": {"origin": "entry point acme = acme_nav", "components": ["planner:acme_straight"]}}
    assert ("note: third-party plugin acme loaded (entry point acme = acme_nav; provides planner:acme_straight)"
            in capsys.readouterr().err)
    first = json.loads((out / "run.json").read_text())["sessions"][-1]["plugins"]["first_party"]
    assert {"builtin", "cbf", "mpc"} <= set(first)


def test_jppd_bench_names_them_too(acme, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from jppd_core import bench_exec

    monkeypatch.setattr(bench_exec, "_CACHE", None)  # the in-process worker's registry, built afresh
    suite = tmp_path / "s.yaml"
    suite.write_text(f"name: s\nseeds: [0]\nepisodes: 1\nmethods: [acme_straight]\nfamilies:\n"
                     f"  - {{scenario: {PLAZA}, overrides: [episode.time_limit=1]}}\n")
    out = tmp_path / "bench"
    assert main(["bench", str(suite), "--out", str(out), "--no-figures", "--n-boot", "10"]) == 0
    assert _third_party(out / "run.json")["acme"]["components"] == ["planner:acme_straight"]


def test_nothing_third_party_is_an_empty_record(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["run", PLAZA, "--planner", "straight", "--set", "episode.time_limit=1", "--out", str(out)]) == 0
    assert _third_party(out / "run.json") == {}


def _deploy_example():
    import importlib.util

    spec = importlib.util.spec_from_file_location("deploy_jppd_cbf", ROOT / "examples" / "deploy_jppd_cbf.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_deployment_loads_only_the_plugins_its_config_lists(acme) -> None:
    from jppd_core.errors import UserError
    from jppd_core.scenario_loading import load_scenario

    deploy = _deploy_example()
    scenario = load_scenario(ROOT / "scenarios" / "jppd_cbf_deployment.yaml")
    registry = deploy.deployment_registry(scenario, deploy.DEPLOY_PLUGINS)
    assert set(registry.loaded) == {"builtin", *deploy.DEPLOY_PLUGINS}
    assert "acme" in registry.skipped and "acme_nav" not in sys.modules  # never imported
    with pytest.raises(UserError) as err:
        deploy.deployment_registry(scenario, ("joint", "kalman"))
    assert err.value.lines == ["stack.safety_filter.type: 'cbf_qp' is provided by none of the listed plugins "
                               "(joint, kalman and the built-in one); expected it in --plugins"]
