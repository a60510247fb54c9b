"""The README's plugin snippet works as printed."""

from __future__ import annotations

import re
import types
from pathlib import Path

from jppd_core import config
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_readme_plugin_snippet_registers_and_drives() -> None:
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    snippet = next(b for b in blocks if "jppd_register_planners" in b)
    module = types.ModuleType("readme_plugin")
    exec(compile(snippet, "README.md", "exec"), module.__dict__)
    registry = Registry.load(entry_points=False)
    registry.register_plugin(module, "readme_plugin")
    assert "goal_seek" in registry.names("planner")
    scenario = load_scenario(ROOT / "scenarios" / "plaza_crossing.yaml", ["episode.time_limit=3"])
    stack = build_stack(scenario, registry, overrides={"planner": config.ComponentSpec(type="goal_seek")})
    history = ClosedLoop(scenario, stack, compute_twin=False).run(1000)
    travelled = history.robot_positions[-1] - history.robot_positions[0]
    to_goal = history.goal - history.start
    assert float(travelled @ to_goal) / float(to_goal @ to_goal) ** 0.5 > 1.0  # it heads for the goal
