"""The example third-party plugin installs the way a user would and registers through its entry point.

It is pip-installed into a temporary ``--target`` folder (nothing touches the environment) and a
fresh interpreter with that folder on ``sys.path`` builds ``Registry.load()``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "custom_planner_plugin"

SCRIPT = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
from jppd_core.config import ComponentSpec
from jppd_core.registry import Registry
from jppd_core.testing import check_component, make_context, make_observation, make_tracks

reg = Registry.load()
out = {"names": reg.names("planner"), "providers": reg.providers("planner"), "failed": reg.failed,
       "loaded": reg.loaded}
if "cautious_straight" in out["names"]:
    ctx = make_context()
    planner = reg.create("planner", ComponentSpec(type="cautious_straight", params={"stop_distance": 1.0}), ctx)
    out["type"] = type(planner).__name__
    check_component("planner", reg.info("planner", "cautious_straight"), ctx)
    obs = make_observation(n_participants=1)
    tracks = make_tracks(obs)
    out["nearest"] = float(np.linalg.norm(tracks.positions, axis=1).min())
    far = reg.create("planner", ComponentSpec(type="cautious_straight", params={"stop_distance": 0.5}), ctx)
    near = reg.create("planner", ComponentSpec(type="cautious_straight", params={"stop_distance": 10.0}), ctx)
    out["moving_speed"] = float(np.hypot(*far.plan(obs, tracks, None).command.as_array()[:2]))
    out["stopped_speed"] = float(np.hypot(*near.plan(obs, tracks, None).command.as_array()[:2]))
    try:
        reg.create("planner", ComponentSpec(type="cautious_straight", params={"stop_distanse": 1.0}), ctx)
    except Exception as e:
        out["typo"] = str(e)
blocked = Registry.load(block=["my_planner"])
out["blocked_names"] = blocked.names("planner")
out["blocked_skipped"] = blocked.skipped
print(json.dumps(out))
"""


def _builds_without_isolation() -> bool:
    """setuptools can build a wheel from the environment alone (>= 70.1, or with `wheel`)."""
    try:
        major, minor = (int(x) for x in metadata.version("setuptools").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return False
    try:
        metadata.version("wheel")
        return True
    except metadata.PackageNotFoundError:
        return (major, minor) >= (70, 1)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("example_plugin")
    src, target = root / "src", root / "site"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-input", "--disable-pip-version-check",
           "--target", str(target), str(src)]
    if _builds_without_isolation():
        cmd.insert(4, "--no-build-isolation")  # offline and fast; otherwise pip fetches setuptools
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}"
    return target


def test_example_plugin_registers_through_its_entry_point(installed: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(installed)], capture_output=True, text=True,
                          timeout=120, env=_env())
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "cautious_straight" in out["names"], out
    assert out["providers"]["cautious_straight"] == "my_planner"
    assert "jppd-example-planner 0.1.0" in out["loaded"]["my_planner"]
    assert out["failed"] == {}
    assert out["type"] == "CautiousStraightPlanner"
    assert out["nearest"] > 0.5 and out["moving_speed"] > 0.1 and out["stopped_speed"] == 0.0
    assert "stack.planner.params.stop_distanse" in out["typo"] and "Did you mean 'stop_distance'?" in out["typo"]
    assert "cautious_straight" not in out["blocked_names"] and "my_planner" in out["blocked_skipped"]
    assert {"orca", "straight"} <= set(out["blocked_names"])


def test_example_plugin_is_kept_out_by_an_empty_allow_list(installed: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(installed)], capture_output=True, text=True,
                          timeout=120, env={**_env(), "JPPD_PLUGINS_ALLOW": ""})
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "cautious_straight" not in out["names"] and "orca" in out["names"]


def _env() -> dict[str, str]:
    """This environment without the plugin policy variables, so the test sees the default policy."""
    return {k: v for k, v in os.environ.items() if k not in ("JPPD_PLUGINS_ALLOW", "JPPD_PLUGINS_BLOCK")}
