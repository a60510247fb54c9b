"""Optional dependencies in the test suite (issue 21: the core is testable without the extras).

- A test module that imports an extra's module at top level starts with
  ``pytest.importorskip("torch", reason="needs the [joint] extra (torch)")``.
- A test that needs one only at run time is marked ``@pytest.mark.needs("casadi")``: it is skipped,
  with the extra named, when the module is missing.
- ``JPPD_TEST_ALL=1`` (set by ``.ci/run``) turns a missing optional module into an error before
  any test runs, so an install that lost an extra cannot pass as a run of skips.
"""

from __future__ import annotations

import importlib.util
import os

import pytest

# module -> the extra of pyproject.toml that installs it
EXTRA_OF = {"torch": "joint", "casadi": "mpc", "osqp": "cbf", "filterpy": "kalman", "ray": "ray",
            "cyclonedds": "ros2", "mcap": "mcap", "mcap_ros2": "mcap", "rosbags": "mcap",
            "cvxpy": "test", "clarabel": "test", "mujoco": "mujoco"}


def missing(module: str) -> bool:
    return importlib.util.find_spec(module) is None


def pytest_configure(config: pytest.Config) -> None:
    if os.environ.get("JPPD_TEST_ALL") == "1":
        absent = [m for m in EXTRA_OF if missing(m)]
        if absent:
            raise pytest.UsageError(
                "JPPD_TEST_ALL=1 but these optional modules are not installed: "
                + ", ".join(f"{m} ([{EXTRA_OF[m]}])" for m in absent)
                + "; install them with `bash scripts/setup.sh test` (jppd[all,test])"
            )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        for mark in item.iter_markers("needs"):
            absent = [m for m in mark.args if missing(m)]
            if absent:
                extras = ", ".join(f"[{EXTRA_OF.get(m, '?')}] ({m})" for m in absent)
                item.add_marker(pytest.mark.skip(reason=f"needs the extra {extras}"))
