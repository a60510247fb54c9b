"""Malformed scenario files (SAFETY.md figure 10): 1,000 seeded mutations of a valid scenario.

Each mutated file must either load (the mutation happened to be valid) or raise ``ConfigError``
whose every line starts with the file name and says what was expected; nothing else may escape,
memory stays bounded, and the command line answers exit code 2 without a traceback.
Replay one case: ``mutate(random.Random(SEED * 100_003 + i))``.
"""

from __future__ import annotations

import copy
import os
import random
import re
import resource
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from jppd_core.config import Scenario
from jppd_core.errors import ConfigError
from jppd_core.scenario_loading import MAX_FILE_BYTES, load_scenario

SEED = 10
CASES = 1000
REPO = Path(__file__).resolve().parents[1]

VALID = """\
name: fuzz_base
family: corridor_bottleneck
description: a scenario touching most sections
world:
  size: [12, 6]
  boundary_walls: true
  walls:
    - [[0, 2], [4, 2]]
  props:
    - {shape: disc, center: [6, 3], radius: 0.4}
    - {shape: box, min: [8, 1], max: [9, 2]}
    - {shape: polygon, vertices: [[2, 4], [3, 4], [2.5, 5]]}
robot:
  kinematics: unicycle
  radius: 0.25
  max_speed: 1.2
  max_accel: 1.5
  max_yaw_rate: 1.5
  start: {fixed: [1, 3]}
  goal: {rect: {min: [10, 2], max: [11.5, 4]}}
  min_start_goal_distance: 4.0
  keep_clear_radius: 1.0
participants:
  time_horizon_s: 2.0
  max_neighbours: 10
  populations:
    - name: walkers
      class: pedestrian
      count: 4
      speed: [0.5, 1.4]
      radius: [0.2, 0.3]
      behaviour: stop_go
      motion_model: mixed
      social_force_share: 0.5
      start: {min: [1, 0.5], max: [3, 5.5]}
      goal: {min: [9, 0.5], max: [11, 5.5]}
      waypoints: [[6, 1]]
      at_goal: new_goal
      inattentive_share: 0.1
      fov_deg: 200
      sensing_range: 8
      spawn_time: [0, 2]
      group_size: [2, 3]
      stop_interval_s: [3, 8]
      pause_s: [1, 3]
      yield_distance: 1.0
    - {class: cart, count: 1, start: {min: [9, 1], max: [11, 2]}, goal: {min: [1, 1], max: [2, 2]}}
  scripted:
    count: 2
    patterns: [linear, zigzag]
    speed: [0.1, 0.6]
    radius: [0.15, 0.45]
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12, fov_deg: 360, noise_std: 0.01, dropout: 0.0}
  odometry: {velocity_noise_std: 0.01, yaw_rate_noise_std: 0.005}
  detection_range: 12
stack:
  tracker: {type: ground_truth}
  predictor: {type: constant_velocity}
  planner: {type: orca, params: {horizon: 2.0, weights: [1, 2, 3]}}
  guidance: {type: none}
  safety_filter: {type: passthrough}
episode: {control_period: 0.1, substeps: 10, time_limit: 60, goal_tolerance: 0.3, history_steps: 8,
          horizon_steps: 16, stale_timeout: 0.15}
metrics: {near_miss_m: 0.2, hard_brake_mps2: 1.0, stall_speed: 0.05}
seeds: {episode_stride: 200}
faults: [{kind: tracker_freeze, at: 3.0}]
"""

BOMB = (
    'b0: &b0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
    + "".join(f"b{i}: &b{i} [" + ",".join([f"*b{i - 1}"] * 9) + "]\n" for i in range(1, 9))
)
TYPO = "abcdefghijklmnopqrstuvwxyz_"
_BASE = yaml.safe_load(VALID)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


# --------------------------------------------------------------------------------------- mutations
def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path in plain data (mappings and lists), the root excluded."""
    out = []
    if isinstance(node, dict):
        for key, value in node.items():
            out.append(prefix + (key,))
            out.extend(_paths(value, prefix + (key,)))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out.append(prefix + (i,))
            out.extend(_paths(value, prefix + (i,)))
    return out


def _get(data: Any, path: tuple) -> Any:
    for key in path:
        data = data[key]
    return data


def _set(data: Any, path: tuple, value: Any) -> None:
    _get(data, path[:-1])[path[-1]] = value


def _random_value(rng: random.Random) -> Any:
    return rng.choice([
        "text", "", "x" * rng.randint(1, 300), 0, -1, 1, 7, 2**31, 10**60, 1.5, -0.0, 1e308, -1e308,
        float("nan"), float("inf"), float("-inf"), True, False, None, [], {}, [1], [1, 2, 3], [[1, 2]],
        {"a": 1}, {"min": [0, 0]}, ["a", "b"], "pedestrian", "orca", "Bad Name", "1.5", "yes", "\t",
    ])


def _deep(rng: random.Random) -> str:
    """Flow text nested 5 to 500 levels (written as text: yaml.safe_dump itself would recurse)."""
    levels = rng.choice([5, 30, 63, 64, 65, 100, 500])
    opens = [rng.choice(["[", "{k: "]) for _ in range(levels)]
    return "".join(opens) + "1" + "".join("]" if o == "[" else "}" for o in reversed(opens))


def _dump(data: Any, rng: random.Random) -> str:
    # The generator may use libyaml for speed; the loader under test is the pure-Python safe loader.
    text = yaml.dump(data, Dumper=_DUMPER, sort_keys=False, default_flow_style=rng.choice([False, None]),
                     width=10_000, allow_unicode=rng.random() < 0.5)
    for quoted in (f"'{DEEP_PLACEHOLDER}'", DEEP_PLACEHOLDER):
        while quoted in text:
            text = text.replace(quoted, _deep(rng), 1)
    return text


def _data_mutation(kind: str, data: dict, rng: random.Random) -> None:
    paths = _paths(data)
    path = rng.choice(paths)
    leaves = [p for p in paths if not isinstance(_get(data, p), (dict, list))]
    numbers = [p for p in leaves if type(_get(data, p)) in (int, float)]
    maps = [()] + [p for p in paths if isinstance(_get(data, p), dict)]
    if kind == "wrong_type":
        _set(data, path, _random_value(rng))
    elif kind == "missing_key":
        keyed = [p for p in paths if isinstance(p[-1], str)]
        victim = rng.choice(keyed)
        del _get(data, victim[:-1])[victim[-1]]
    elif kind == "unknown_key":
        target = _get(data, rng.choice(maps))
        if target and rng.random() < 0.5:  # a near miss of an existing key
            key = list(target)[rng.randrange(len(target))]
            i = rng.randrange(len(key))
            key = key[:i] + rng.choice(TYPO) + key[i + 1:]
        else:
            key = "".join(rng.choice(TYPO) for _ in range(rng.randint(1, 12)))
        target[key] = _random_value(rng)
    elif kind == "bad_number":
        _set(data, rng.choice(numbers), rng.choice(
            [float("nan"), float("inf"), float("-inf"), -1, -0.5, -1e-9, -1e308, 0, 0.0]))
    elif kind == "huge_value":
        _set(data, rng.choice(leaves), rng.choice(
            [1e308, -1e308, 10**63, "y" * 20_000, list(range(3000)), [[0.0, 0.0]] * 2000]))
    elif kind == "deep_nesting":
        _set(data, rng.choice(leaves), DEEP_PLACEHOLDER)
    else:
        raise AssertionError(kind)


def _text_mutation(kind: str, text: str, rng: random.Random) -> str | bytes:
    raw = text.encode()
    if kind == "duplicate_key":
        lines = text.splitlines(keepends=True)
        keyed = [i for i, line in enumerate(lines) if re.match(r"^\s*[A-Za-z_]\w*:", line)]
        i = rng.choice(keyed)
        return "".join(lines[: i + 1] + [lines[i]] + lines[i + 1:])
    if kind == "huge_file":
        pad = MAX_FILE_BYTES + rng.randint(1, 4096)
        if rng.random() < 0.5:
            return text + "# " + "p" * pad + "\n"
        return text + "pad: [" + "1, " * (pad // 3) + "1]\n"
    if kind == "alias_bomb":
        levels = rng.randint(5, 9)
        bomb = "".join(BOMB.splitlines(keepends=True)[:levels])
        return bomb + text if rng.random() < 0.5 else text + bomb + f"description: *b{levels - 1}\n"
    if kind == "python_tag":
        lines = text.splitlines(keepends=True)
        i = rng.choice([i for i, line in enumerate(lines) if re.match(r"^\w+:", line)])
        key = lines[i].split(":")[0]
        tag = rng.choice(["!!python/object/apply:os.system", "!!python/object/new:os.system",
                          "!!python/name:os.system", "!!python/module:os", "!custom"])
        lines[i] = f"{key}: {tag} [\"touch {MARKER_PLACEHOLDER}\"]\n"
        return "".join(lines)
    if kind == "byte_garbage":
        buf = bytearray(raw)
        for _ in range(rng.randint(1, 40)):
            buf[rng.randrange(len(buf))] = rng.randrange(256)
        return bytes(buf)
    if kind == "random_bytes":
        return bytes(rng.randrange(256) for _ in range(rng.randint(0, 4000)))
    if kind == "truncation":
        return raw[: rng.randrange(len(raw))]
    if kind == "non_mapping":
        return rng.choice(["- 1\n- 2\n", "just text\n", "42\n", "null\n", "[name, t]\n", "", "   \n# c\n"])
    raise AssertionError(kind)


MARKER_PLACEHOLDER = "@MARKER@"
DEEP_PLACEHOLDER = "@DEEP@"
DATA_KINDS = ["wrong_type", "missing_key", "unknown_key", "bad_number", "huge_value", "deep_nesting"]
DATA_WEIGHTS = [3, 2, 2, 3, 1, 1]
TEXT_KINDS = ["duplicate_key", "alias_bomb", "python_tag", "byte_garbage", "random_bytes", "truncation",
              "non_mapping", "huge_file"]


def mutate(rng: random.Random) -> tuple[list[str], str | bytes]:
    """One seeded mutation of VALID: (the kinds applied, the file content)."""
    data = copy.deepcopy(_BASE)
    kinds: list[str] = []
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        kind = rng.choices(DATA_KINDS, DATA_WEIGHTS)[0]
        _data_mutation(kind, data, rng)
        kinds.append(kind)
    text = _dump(data, rng)
    if rng.random() < 0.45:
        weights = [8, 4, 4, 5, 2, 5, 2, 1]  # huge files are cheap to refuse but costly to write
        kind = rng.choices(TEXT_KINDS, weights)[0]
        kinds.append(kind)
        return kinds, _text_mutation(kind, text, rng)
    return kinds, text


def _write(path: Path, content: str | bytes, marker: Path) -> None:
    if isinstance(content, str):
        content = content.encode("utf-8", "surrogatepass")
    path.write_bytes(content.replace(MARKER_PLACEHOLDER.encode(), str(marker).encode()))


def _check_lines(path: Path, lines: list[str], label: str) -> None:
    assert lines, label
    assert len(lines) <= 6, (label, lines)
    for n, line in enumerate(lines):
        if n == len(lines) - 1 and re.fullmatch(r"\.\.\. and \d+ more problems?", line):
            continue
        assert line.startswith(f"{path}: "), (label, line)
        assert "expected" in line and "\n" not in line, (label, line)
        assert "Traceback" not in line and "Error:" not in line, (label, line)


# ------------------------------------------------------------------------------------------- tests
def test_base_scenario_is_valid(tmp_path: Path) -> None:
    path = tmp_path / "base.yaml"
    path.write_text(VALID)
    scenario = load_scenario(path)
    assert isinstance(scenario, Scenario) and len(scenario.world.props) == 3


def test_thousand_mutations_load_or_fail_plainly(tmp_path: Path) -> None:
    marker = tmp_path / "side_effect"
    outcomes: dict[str, int] = {"valid": 0, "config_error": 0}
    by_kind: dict[str, int] = {}
    # Peak RSS, not tracemalloc (which would triple the run time), bounds memory here; the alias-bomb
    # test in test_scenario_loading.py bounds it with tracemalloc.
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    for i in range(CASES):
        rng = random.Random(SEED * 100_003 + i)
        kinds, content = mutate(rng)
        for kind in kinds:
            by_kind[kind] = by_kind.get(kind, 0) + 1
        path = tmp_path / f"case_{i:04d}.yaml"
        _write(path, content, marker)
        label = f"case {i} ({'+'.join(kinds)})"
        try:
            scenario = load_scenario(path)
        except ConfigError as err:
            _check_lines(path, err.lines, label)
            outcomes["config_error"] += 1
        except Exception as err:  # anything else escaping is the failure this test looks for
            pytest.fail(f"{label}: {type(err).__name__}: {err!s:.300} escaped; file starts {content[:200]!r}")
        else:
            assert isinstance(scenario, Scenario), label
            outcomes["valid"] += 1
        path.unlink()
    rss_growth_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before) / 1024
    assert not marker.exists(), "a python tag ran"
    assert sum(outcomes.values()) == CASES
    assert outcomes["config_error"] > 0.7 * CASES, outcomes
    assert set(by_kind) == set(DATA_KINDS + TEXT_KINDS), by_kind
    assert rss_growth_mib < 128, f"peak RSS grew by {rss_growth_mib:.0f} MiB"
    # the time it takes is a figure of benchmarks/unit_timings.py, not an assertion here


# A handful of hostile files, each from the mutation stream: the command line says exit code 2,
# one plain line per problem, no traceback, bounded memory.
CLI_KINDS = ["alias_bomb", "python_tag", "byte_garbage", "truncation", "duplicate_key", "huge_file",
             "bad_number", "deep_nesting"]


def _first_case_of(kind: str) -> tuple[int, str | bytes]:
    for i in range(100_000):
        rng = random.Random(SEED * 100_003 + i)
        kinds, content = mutate(rng)
        if kinds[-1] == kind:
            return i, content
    raise AssertionError(kind)


def test_command_line_exit_code_two_without_traceback(tmp_path: Path) -> None:
    marker = tmp_path / "side_effect"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "plugins")])}
    peaks = tmp_path / "peaks"
    # Each child records its own peak: VmHWM of its address space (reset at exec). RUSAGE_CHILDREN
    # would include every earlier test's children, and even a child's own ru_maxrss carries the
    # forking pytest process's resident size over the exec.
    code = ("import atexit, sys; from jppd_core.scenario_loading import main_validate; "
            "hwm = lambda: next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')); "
            f"atexit.register(lambda: open({str(peaks)!r}, 'a').write(str(hwm()) + chr(10))); "
            "sys.exit(main_validate(sys.argv[1:]))")
    files = []
    for kind in CLI_KINDS:
        i, content = _first_case_of(kind)
        path = tmp_path / f"{kind}_{i}.yaml"
        _write(path, content, marker)
        files.append(path)
    for path in files:
        proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True,
                              env=env, cwd=tmp_path, timeout=120)
        if proc.returncode == 0:  # the mutation happened to be valid
            assert proc.stdout == f"{path}: ok\n", proc.stdout
            continue
        assert proc.returncode == 2, (path.name, proc.returncode, proc.stderr)
        assert "Traceback" not in proc.stderr, proc.stderr
        _check_lines(path, proc.stderr.splitlines(), path.name)
    valid = tmp_path / "valid.yaml"
    valid.write_text(VALID)
    proc = subprocess.run([sys.executable, "-c", code, str(valid)], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=120)
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, f"{valid}: ok\n", "")
    assert not marker.exists()
    recorded = [int(x) for x in peaks.read_text().split()]
    assert len(recorded) == len(files) + 1
    peak_kib = max(recorded)
    assert peak_kib < 512 * 1024, f"a validate process peaked at {peak_kib / 1024:.0f} MiB"


def test_mutations_are_reproducible() -> None:
    a = [mutate(random.Random(SEED * 100_003 + i)) for i in range(20)]
    b = [mutate(random.Random(SEED * 100_003 + i)) for i in range(20)]
    assert a == b

