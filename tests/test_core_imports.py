"""The core is algorithm-free: importing all of jppd_core pulls in no heavy solver and no plugin."""

from __future__ import annotations

import json
import subprocess
import sys

FORBIDDEN = ("torch", "casadi", "osqp", "cvxpy", "filterpy")

SCRIPT = r"""
import importlib, json, pkgutil, sys
import jppd_core
names, failed = [], {}
for mod in pkgutil.walk_packages(jppd_core.__path__, "jppd_core."):
    if mod.name.rsplit(".", 1)[-1] == "__main__":
        continue  # importing it would run the CLI
    try:
        importlib.import_module(mod.name)
        names.append(mod.name)
    except Exception as e:
        failed[mod.name] = f"{type(e).__name__}: {e}"
print(json.dumps({"imported": names, "failed": failed, "modules": sorted(sys.modules)}))
"""


def _import_everything() -> dict:
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_every_core_module_imports_without_heavy_or_plugin_modules() -> None:
    result = _import_everything()
    assert not result["failed"], f"jppd_core submodules that fail to import: {result['failed']}"
    assert {"jppd_core.registry", "jppd_core.hookspecs", "jppd_core.testing", "jppd_core.adapters"} <= set(
        result["imported"]
    )
    loaded = result["modules"]
    heavy = sorted(m for m in loaded if m.split(".")[0] in FORBIDDEN)
    assert not heavy, f"the core imported {heavy}; keep these inside plugins (STYLE.md convention 1)"
    plugins = sorted(m for m in loaded if m.startswith("jppd_") and m.split(".")[0] != "jppd_core")
    assert not plugins, f"the core imported plugin modules {plugins}; the core never imports a plugin"


ORCA_STACK = r"""
import json, sys
from pathlib import Path
from jppd_core import config
from jppd_core.loop import build_stack
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario
registry = Registry.load()  # every installed plugin registers, none builds
scenario = load_scenario(sys.argv[1])
stack = build_stack(scenario, registry, overrides={"planner": config.ComponentSpec(type="orca")})
print(json.dumps({"planner": stack.planner_name, "modules": sorted(sys.modules)}))
"""
HEAVY = ("torch", "casadi", "osqp", "cvxpy", "filterpy", "matplotlib", "rerun", "ray")


def test_registering_every_plugin_and_building_an_orca_stack_imports_no_heavy_library() -> None:
    # issue 20 item 15: `jppd run --planner orca` spent about 20 s importing solvers it never used
    from pathlib import Path

    plaza = Path(__file__).resolve().parents[1] / "scenarios" / "plaza_crossing.yaml"
    proc = subprocess.run([sys.executable, "-c", ORCA_STACK, str(plaza)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["planner"] == "orca"
    heavy = sorted(m for m in result["modules"] if m.split(".")[0] in HEAVY)
    assert "torch" not in result["modules"]
    assert not heavy, f"registering the plugins or building orca imported {heavy}; import them when built"
