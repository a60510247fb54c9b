"""Scenario loading: safe YAML, overrides, and one plain line per problem (SAFETY.md rule 7)."""

from __future__ import annotations

import builtins
import math
import os
import tracemalloc
import typing
from pathlib import Path

import pydantic
import pytest

from jppd_core import config
from jppd_core.errors import ConfigError
from jppd_core.scenario_loading import (
    MAX_FILE_BYTES,
    MAX_PROBLEMS_SHOWN,
    load_scenario,
    load_yaml_file,
    main_validate,
    validate_file,
)

MINIMAL = """\
name: t
family: plaza_crossing
world: {size: [10, 8]}
robot: {start: {fixed: [1, 4]}, goal: {fixed: [9, 4]}}
participants:
  populations:
    - {class: pedestrian, count: 3, start: {min: [3, 0.5], max: [7, 1.5]}, goal: {min: [3, 6.5], max: [7, 7.5]}}
"""

BILLION_LAUGHS = (
    'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
    + "".join(f"{chr(98 + i)}: &{chr(98 + i)} [" + ",".join([f"*{chr(97 + i)}"] * 9) + "]\n" for i in range(8))
)


@pytest.fixture
def write(tmp_path: Path):
    """Write text (or bytes) to a scenario file in tmp_path and return its path."""

    def _write(content: str | bytes, name: str = "scenario.yaml") -> Path:
        path = tmp_path / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
        return path

    return _write


def problems(path: Path, overrides: typing.Sequence[str] = ()) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_scenario(path, overrides)
    lines = info.value.lines
    assert lines, "a ConfigError always has at least one line"
    return lines


def assert_line(line: str, path: Path, where: str | None, found: str, expected: str) -> None:
    """One problem line: ``FILE: where: found ...; expected ...`` with the given parts."""
    prefix = f"{path}: {where}: " if where else f"{path}: "
    assert line.startswith(prefix), line
    head, sep, tail = line.partition("; expected ")
    assert sep, line
    assert found in head[len(prefix):], line
    assert expected in tail, line


def with_population(**fields: str) -> str:
    extra = "".join(f", {k}: {v}" for k, v in fields.items())
    return MINIMAL.replace("count: 3,", f"count: 3{extra},")


# ------------------------------------------------------------------------------------------ valid
def test_minimal_scenario_loads_and_is_frozen(write) -> None:
    scenario = load_scenario(write(MINIMAL))
    assert isinstance(scenario, config.Scenario)
    assert scenario.world.size == (10.0, 8.0)
    assert scenario.robot.start.fixed == (1.0, 4.0)
    assert scenario.robot.max_speed == 1.0  # default
    pop = scenario.participants.populations[0]
    assert pop.participant_class == "pedestrian" and pop.count == 3
    assert pop.speed_band() == config.CLASS_DEFAULTS["pedestrian"]["speed"]
    with pytest.raises(pydantic.ValidationError):
        scenario.name = "other"  # type: ignore[misc]
    with pytest.raises(pydantic.ValidationError):
        scenario.robot.max_speed = 5.0  # type: ignore[misc]


def test_load_yaml_file_returns_plain_data(write) -> None:
    data = load_yaml_file(write(MINIMAL))
    assert data["world"] == {"size": [10, 8]}
    assert data["participants"]["populations"][0]["class"] == "pedestrian"


def test_yaml_dialect_quirks_are_tamed(write) -> None:
    data = load_yaml_file(write(
        "a: 1e-3\nb: 2024-01-01\nc: =\nd: .nan\ne: !!str 12\nbase: &b {x: 1, y: 2}\nm: {<<: *b, y: 3}\n"
    ))
    assert data["a"] == 0.001  # YAML 1.2 / JSON spelling is a float, not the string '1e-3'
    assert data["b"] == "2024-01-01"  # dates stay strings
    assert data["c"] == "="
    assert isinstance(data["d"], float) and math.isnan(data["d"])
    assert data["e"] == "12"
    assert data["m"] == {"x": 1, "y": 3}  # merge keys work; explicit keys win


def test_participant_class_may_be_spelled_by_name(write) -> None:
    scenario = load_scenario(write(MINIMAL.replace("class: pedestrian", "participant_class: cart")))
    assert scenario.participants.populations[0].participant_class == "cart"


# ----------------------------------------------------------------------------- schema problems
POP = "participants.populations.0"

SCHEMA_CASES = [
        (MINIMAL + "robto: {}\n", "robto", "unknown key 'robto' (line 8)",
         "no such key; did you mean 'robot'? (known keys: name, family"),
        (MINIMAL.replace("fixed: [9, 4]}", "fixed: [9, 4]}, max_sped: 2"), "robot.max_sped", "unknown key 'max_sped'",
         "did you mean 'max_speed'?"),
        (with_population(speed="[.nan, 1.0]"), f"{POP}.speed.0", "nan", "a finite number >= 0"),
        (with_population(speed="[-0.5, 1.0]"), f"{POP}.speed.0", "-0.5", "a number >= 0"),
        (with_population(radius="[0.2, .inf]"), f"{POP}.radius.1", "inf", "a finite number > 0"),
        (with_population(speed="[1.2, 0.5]"), f"{POP}.speed", "[1.2, 0.5]", "a [low, high] band with low <= high"),
        (with_population(speed="[1.0]"), f"{POP}.speed", "[1.0]", "a list of 2 numbers"),
        (with_population(speed="fast"), f"{POP}.speed", "'fast'", "a list of 2 numbers >= 0 or null"),
        (with_population(count="3.5").replace("count: 3, ", ""), f"{POP}.count", "3.5",
         "an integer from 0 to 64"),
        (with_population(behaviour="dance"), f"{POP}.behaviour", "'dance'",
         "one of: crossing, group, stop_go, corridor_following, yielding"),
        (MINIMAL.replace("class: pedestrian, ", ""), f"{POP}.class", "nothing",
         "one of: pedestrian, cart, wheelchair (a required key)"),
        (MINIMAL.replace("class: pedestrian", "participant_class: robot"), f"{POP}.participant_class", "'robot'",
         "one of: pedestrian, cart, wheelchair"),
        (MINIMAL.replace("fixed: [9, 4]", "fixed: [9, 4, 1]"), "robot.goal.fixed", "[9, 4, 1]",
         "a list of 2 numbers"),
        (MINIMAL.replace("fixed: [9, 4]}", "fixed: [9, 4]}, kinematics: car"), "robot.kinematics", "'car'",
         "one of: holonomic, unicycle"),
        (MINIMAL.replace("fixed: [9, 4]}", "fixed: [9, 4]}, max_speed: yes"), "robot.max_speed", "True",
         "a number > 0"),
        (MINIMAL.replace("fixed: [9, 4]}", "fixed: [9, 4]}, max_speed: '1.5'"), "robot.max_speed", "'1.5'",
         "a number > 0"),
        (MINIMAL.replace("goal: {fixed: [9, 4]}", "goal: {}"), "robot.goal", "{}", "exactly one of 'fixed' or 'rect'"),
        (MINIMAL.replace("goal: {min: [3, 6.5]", "goal: {min: [8, 6.5]"), f"{POP}.goal",
         "{'min': [8.0, 6.5], 'max': [7.0, 7.5]}", "min < max on both axes"),
        (MINIMAL + "sensors: {lidar: {range_min: 20}}\n", "sensors.lidar.range_min", "20.0",
         "a number below range_max (12)"),
        (MINIMAL.replace("{size: [10, 8]}", "{size: [10, 8], props: [{shape: star}]}"), "world.props.0.shape",
         "'star'", "one of: disc, polygon, box"),
        (MINIMAL.replace("{size: [10, 8]}", "{size: [10, 8], props: [{shape: box, min: [2, 2], max: [1, 3]}]}"),
         "world.props.0", "{'min': [2.0, 2.0], 'max': [1.0, 3.0]}", "min < max on both axes"),
        (MINIMAL.replace("{size: [10, 8]}", "{size: [10, 8], boundary_walls: 1}"), "world.boundary_walls", "1",
         "true or false"),
        (MINIMAL + "stack: {planner: {type: My-Planner}}\n", "stack.planner.type", "'My-Planner'",
         "a lowercase name such as 'orca'"),
        (MINIMAL + "episode: {control_period: 0}\n", "episode.control_period", "0", "a number > 0 and <= 1"),
        (MINIMAL.replace("name: t", "name: ''"), "name", "''", "a non-empty string"),
        (MINIMAL.replace("name: t\n", ""), "name", "nothing", "a string (a required key)"),
        (MINIMAL.replace("name: t", "name: " + "x" * 100), "name", "'xxxxxxxx", "a string of at most 64 characters"),
        (MINIMAL + "faults: [1]\n", "faults.0", "1", "a mapping"),
]


@pytest.mark.parametrize("text, where, found, expected", SCHEMA_CASES, ids=[c[1] for c in SCHEMA_CASES])
def test_schema_problem_gives_one_plain_line(write, text: str, where: str, found: str, expected: str) -> None:
    path = write(text)
    lines = problems(path)
    assert len(lines) == 1, lines
    assert_line(lines[0], path, where, found, expected)


def test_found_part_is_shortened(write) -> None:
    path = write(MINIMAL.replace("name: t", "name: " + "y" * 500))
    (line,) = problems(path)
    found = line.partition(": found ")[2].partition(" (line")[0]
    assert 10 < len(found) <= 40 and found.endswith("...")


def _float_leaves(model: type[pydantic.BaseModel], prefix: str, data: typing.Any):
    """(dotted path, is_pair) of every float field reachable from data that already exists in it."""
    for name, info in model.model_fields.items():
        key = info.alias or name
        path = f"{prefix}{key}"
        tp = info.annotation
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if typing.get_origin(tp) in (typing.Union, __import__("types").UnionType) and len(args) == 1:
            tp = args[0]
        base = typing.get_args(tp)[0] if typing.get_origin(tp) is typing.Annotated else tp
        if base is float:
            yield path, False
        elif typing.get_origin(tp) is tuple and all(
            (typing.get_args(a)[0] if typing.get_origin(a) is typing.Annotated else a) is float
            for a in typing.get_args(tp)
        ):
            yield path, True
        elif isinstance(tp, type) and issubclass(tp, pydantic.BaseModel):
            yield from _float_leaves(tp, path + ".", data.get(key) if isinstance(data, dict) else None)
        elif typing.get_origin(tp) is list and isinstance(data, dict) and data.get(key):
            item = typing.get_args(tp)[0]
            if isinstance(item, type) and issubclass(item, pydantic.BaseModel):
                yield from _float_leaves(item, f"{path}.0.", data[key][0])


FLOAT_LEAVES = sorted(set(_float_leaves(
    config.Scenario, "",
    {"participants": {"populations": [{}]}},
)))


def test_float_leaves_cover_the_schema() -> None:
    paths = {p for p, _ in FLOAT_LEAVES}
    assert {"robot.max_speed", "robot.radius", f"{POP}.speed", f"{POP}.radius", "participants.scripted.speed",
            "sensors.lidar.range_max", "episode.time_limit", "metrics.hard_brake_mps2", "world.size"} <= paths
    assert len(paths) > 40


@pytest.mark.parametrize("path, is_pair", FLOAT_LEAVES, ids=[p for p, _ in FLOAT_LEAVES])
@pytest.mark.parametrize("bad", [".nan", ".inf", "-.inf"])
def test_every_float_field_rejects_nan_and_inf(write, path: str, is_pair: bool, bad: str) -> None:
    scenario = write(MINIMAL)
    value = f"[{bad}, 1.0]" if is_pair else bad
    lines = problems(scenario, [f"{path}={value}"])
    where = f"{path}.0" if is_pair else path
    hits = [line for line in lines if line.startswith(f"{scenario}: {where}: found ") and "finite number" in line]
    assert hits, lines


SPEEDS_RADII_LIMITS = [
    "robot.radius", "robot.max_speed", "robot.max_accel", "robot.max_yaw_rate", "robot.min_start_goal_distance",
    "robot.keep_clear_radius", f"{POP}.speed", f"{POP}.radius", f"{POP}.sensing_range", f"{POP}.yield_distance",
    f"{POP}.fov_deg", f"{POP}.spawn_time", f"{POP}.stop_interval_s", f"{POP}.pause_s",
    "participants.scripted.speed", "participants.scripted.radius", "participants.time_horizon_s",
    "sensors.lidar.range_min", "sensors.lidar.range_max", "sensors.lidar.noise_std", "sensors.lidar.fov_deg",
    "sensors.odometry.velocity_noise_std", "sensors.odometry.yaw_rate_noise_std", "sensors.detection_range",
    "episode.control_period", "episode.time_limit", "episode.goal_tolerance", "episode.stale_timeout",
    "metrics.near_miss_m", "metrics.hard_brake_mps2", "metrics.stall_speed", "metrics.at_fault_speed",
    "world.size",
]


@pytest.mark.parametrize("path", SPEEDS_RADII_LIMITS)
def test_negative_speeds_radii_and_limits_are_rejected(write, path: str) -> None:
    scenario = write(MINIMAL)
    is_pair = dict(FLOAT_LEAVES)[path]
    lines = problems(scenario, [f"{path}={'[-1, 1]' if is_pair else -1}"])
    where = f"{path}.0" if is_pair else path
    hits = [line for line in lines if line.startswith(f"{scenario}: {where}: found -1") and "expected a " in line]
    assert hits, lines


def test_many_problems_show_five_then_and_n_more(write) -> None:
    text = MINIMAL.replace("fixed: [9, 4]}", "fixed: [9, 4]}, radius: -1, max_speed: .nan, max_accel: x, "
                                             "max_yaw_rate: [], kinematics: car, keep_clear_radius: -2")
    text += "extra1: 1\nextra2: 2\n"
    path = write(text)
    lines = problems(path)
    assert len(lines) == MAX_PROBLEMS_SHOWN + 1
    assert lines[-1] == "... and 3 more problems"
    for line in lines[:-1]:
        assert line.startswith(f"{path}: ") and "; expected " in line


# ---------------------------------------------------------------------------------- file problems
FILE_CASES = [
        ("", None, "an empty file", "a YAML mapping of scenario keys"),
        ("# only a comment\n\n", None, "an empty file", "a YAML mapping"),
        ("- 1\n- 2\n", "(top level)", "[1, 2] (a list)", "a mapping of scenario keys"),
        ("just a string\n", "(top level)", "'just a string' (a string)", "a mapping"),
        (b"name: t\nfamily: \xff\xfe\n", "line 2:9", "the byte 0xff, which is not UTF-8", "a UTF-8 text file"),
        ("name: t\x00\n", "line 1:8", "the control character U+0000", "printable text"),
        ("name: t\nworld: {size: [1, 2}\n", "line 2:20", "invalid YAML", "valid YAML"),
        ("name: t\n  family: x\n", "line 2:9", "invalid YAML: mapping values are not allowed here", "valid YAML"),
        ("name: t\n---\nname: u\n", "line 2:1", "a second YAML document", "a single document per file"),
        ("a: *nowhere\n", "line 1:4", "undefined alias 'nowhere'", "valid YAML"),
        ("a: &x 1\nb: &x 2\n", "line 2:4", "a second anchor &x, the first at line 1:4", "each anchor name"),
        ("a: &a [1, *a]\n", None, "an alias that refers to itself", "without recursive aliases"),
        ("a: " + "[" * 200 + "]" * 200 + "\n", "a.0.0.0.0.0.....0.0.0.0", "nesting deeper than 64 levels",
         "at most 64 levels"),
        ("a: 1" + "0" * 5000 + "\n", "a", "an integer of 5,001 characters", "at most 64 characters"),
        ("? [a, b]\n: 1\n", "(top level)", "a list or mapping used as a key", "a plain key"),
        ("a: !!int twelve\n", "a", "!!int 'twelve'", "a valid int"),
        ("a: <<\n", "a", "'<<' as a value", "merge key"),
        ("1: a\n", "1", "key 1", "keys that are strings"),
]


@pytest.mark.parametrize("content, where, found, expected", FILE_CASES, ids=[c[2][:30] for c in FILE_CASES])
def test_file_problem_gives_one_plain_line(write, content, where, found, expected) -> None:
    path = write(content)
    lines = problems(path)
    if content == "1: a\n":  # also reports the missing keys
        lines = [line for line in lines if f": {where}: " in line]
    assert len(lines) == 1, lines
    assert_line(lines[0], path, where, found, expected)


def test_missing_file_directory_and_device(tmp_path: Path) -> None:
    missing = tmp_path / "nope.yaml"
    assert_line(problems(missing)[0], missing, None, "no such file", "an existing scenario file")
    assert_line(problems(tmp_path)[0], tmp_path, None, "a directory", "a scenario file")
    if os.path.exists("/dev/zero"):  # never read: a device would stream forever
        assert_line(problems(Path("/dev/zero"))[0], Path("/dev/zero"), None, "a special file", "a regular")


def test_file_over_size_cap_is_refused_before_reading(write, monkeypatch) -> None:
    path = write("name: t\n" + "#" * MAX_FILE_BYTES)
    reads = []
    real_open = builtins.open
    monkeypatch.setattr(builtins, "open", lambda *a, **k: reads.append(a) or real_open(*a, **k))
    (line,) = problems(path)
    assert reads == []  # refused from the size alone
    assert_line(line, path, None, f"a file of {MAX_FILE_BYTES + 8:,} bytes", "at most 1,048,576 bytes (1 MiB)")


@pytest.mark.parametrize(
    "text, where, key, first_line",
    [
        (MINIMAL.replace("name: t\n", "name: t\nname: u\n"), "name", "'name'", 1),
        (MINIMAL.replace("fixed: [1, 4]}", "fixed: [1, 4], fixed: [2, 4]}"), "robot.start.fixed", "'fixed'", 4),
        (MINIMAL.replace("count: 3,", "count: 3, count: 4,"), f"{POP}.count", "'count'", 7),
        (MINIMAL + "stack:\n  planner:\n    type: orca\n    params:\n      deep: {a: 1, a: 2}\n",
         "stack.planner.params.deep.a", "'a'", 12),
        (MINIMAL + "faults:\n  - {kind: x}\n  - {kind: y, at: 1, at: 2}\n", "faults.1.at", "'at'", 10),
    ],
)
def test_duplicate_keys_are_refused_at_any_depth(write, text, where, key, first_line) -> None:
    path = write(text)
    (line,) = problems(path)
    assert_line(line, path, where, f"a second {key} key", "each key at most once in a mapping")
    assert f"the first is on line {first_line}" in line


@pytest.mark.parametrize(
    "tag",
    [
        "!!python/object/apply:os.system",
        "!!python/object/new:os.system",
        "!!python/object/apply:subprocess.check_output",
    ],
)
def test_python_tags_are_refused_and_never_run(write, tmp_path: Path, tag: str) -> None:
    marker = tmp_path / "pwned"
    path = write(MINIMAL + f"description: {tag} [\"touch {marker}\"]\n")
    for attempt in (lambda: load_scenario(path), lambda: load_yaml_file(path)):
        with pytest.raises(ConfigError) as info:
            attempt()
        assert_line(info.value.lines[0], path, "description", f"tag '{tag}'", "a plain YAML value without tags")
    assert validate_file(path)
    assert not marker.exists()


@pytest.mark.parametrize("value", ["!!python/name:os.system", "!!python/module:os", "!custom x",
                                   "!!binary aGk=", "!!set {a}", "!!timestamp 2001-01-01", "!<tag:evil,2000:x> 1"])
def test_other_tags_are_refused(write, value: str) -> None:
    path = write(MINIMAL + f"description: {value}\n")
    (line,) = problems(path)
    assert_line(line, path, "description", "tag ", "a plain YAML value without tags")


def test_alias_bomb_is_refused_with_bounded_memory(write) -> None:
    # how quickly is a figure of benchmarks/unit_timings.py
    path = write(BILLION_LAUGHS)
    tracemalloc.start()
    try:
        lines = problems(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert_line(lines[0], path, None, "aliases expanding to more than 50,000 values", "no alias bombs")
    assert peak < 16 * 2**20, f"peak {peak / 2**20:.1f} MiB"


def test_wide_alias_fan_out_is_refused(write) -> None:
    path = write("a: &a [" + ",".join(["1"] * 1000) + "]\nb: [" + ",".join(["*a"] * 100) + "]\n")
    assert_line(problems(path)[0], path, None, "aliases expanding to more than 50,000 values", "no alias bombs")


def test_small_aliases_are_fine(write) -> None:
    text = MINIMAL.replace("start: {min: [3, 0.5], max: [7, 1.5]}", "start: &band {min: [3, 0.5], max: [7, 1.5]}")
    text = text.replace("goal: {min: [3, 6.5], max: [7, 7.5]}", "goal: *band")
    pop = load_scenario(write(text)).participants.populations[0]
    assert pop.goal == pop.start


# -------------------------------------------------------------------------------------- overrides
def test_overrides_apply(write) -> None:
    scenario = load_scenario(write(MINIMAL), [
        "robot.max_speed=1.2",
        f"{POP}.count=5",
        f"{POP}.class=cart",
        f"{POP}.speed=[0.5, 1.0]",
        "robot.goal={rect: {min: [8, 3], max: [9.5, 5]}}",
        "sensors.lidar.beams=90",
        "stack.planner.params.horizon=1e-3",
        "episode.time_limit=null",
        "description='a: quoted, string'",
        "participants.populations.1={class: wheelchair, count: 1, start: {min: [0, 0], max: [1, 1]}, "
        "goal: {min: [8, 6], max: [9, 7]}}",
    ])
    assert scenario.robot.max_speed == 1.2
    pop = scenario.participants.populations[0]
    assert (pop.count, pop.participant_class, pop.speed) == (5, "cart", (0.5, 1.0))
    assert scenario.robot.goal.rect is not None and scenario.robot.goal.fixed is None
    assert scenario.sensors.lidar.beams == 90
    assert scenario.stack.planner.type == "orca"  # the default planner, tuned
    assert scenario.stack.planner.params == {"horizon": 0.001}
    assert scenario.episode.time_limit is None
    assert scenario.description == "a: quoted, string"
    assert scenario.participants.populations[1].participant_class == "wheelchair"


def test_override_of_a_list_item_and_of_the_written_spelling(write) -> None:
    path = write(MINIMAL.replace("class: pedestrian", "participant_class: pedestrian").replace(
        "count: 3,", "count: 3, speed: [0.3, 1.0],"))
    pop = load_scenario(path, [f"{POP}.speed.1=1.4", f"{POP}.class=cart"]).participants.populations[0]
    assert pop.speed == (0.3, 1.4) and pop.participant_class == "cart"


@pytest.mark.parametrize(
    "override, found, expected",
    [
        ("robto.max_speed=2", "unknown key 'robto'", "no such key; did you mean 'robot'?"),
        ("robot.max_sped=2", "unknown key 'max_sped' in robot", "did you mean 'max_speed'? (known keys: kinematics"),
        ("robot.max_speed.x=1", "key 'x' below robot.max_speed, which is a number > 0",
         "a key path that ends at robot.max_speed"),
        ("participants.populations.3.count=1", "index 3 but participants.populations has 1 item",
         "an index from 0 to 0"),
        ("participants.populations.first.count=1", "'first' where participants.populations takes a list index",
         "an index such as 0"),
        (f"{POP}.speed.0=1", f"no list at {POP}.speed to index into", f"set the whole list, e.g. {POP}.speed=[...]"),
        ("robot.max_speed", "'robot.max_speed' without '='", "KEY.PATH=VALUE"),
        ("robot..max_speed=1", "the key path 'robot..max_speed'", "KEY.PATH=VALUE"),
        ("=1", "the key path ''", "KEY.PATH=VALUE"),
        ("robot.max_speed=!!python/name:os.system", "a VALUE that is not plain YAML: tag", "without tags"),
        ("robot.max_speed=[1,", "a VALUE that is not plain YAML: invalid YAML", "valid YAML"),
        ("world.props.0.radius=1", "no list at world.props to index into", "set the whole list"),
    ],
)
def test_bad_override_is_reported_naming_it(write, override: str, found: str, expected: str) -> None:
    path = write(MINIMAL)
    (line,) = problems(path, [override])
    assert_line(line, path, f"--set {override}", found, expected)


def test_override_values_are_validated_and_attributed(write) -> None:
    path = write(MINIMAL)
    lines = problems(path, ["robot.max_speed=-1", f"{POP}.speed=[.nan, 1]"])
    assert_line(lines[0], path, "robot.max_speed", "-1 (from --set robot.max_speed=-1)", "a number > 0")
    assert_line(lines[1], path, f"{POP}.speed.0", f"nan (from --set {POP}.speed=[.nan, 1])", "a finite number >= 0")


def test_all_bad_overrides_are_reported_together(write) -> None:
    path = write(MINIMAL)
    lines = problems(path, [f"nokey{i}=1" for i in range(8)])
    assert len(lines) == MAX_PROBLEMS_SHOWN + 1 and lines[-1] == "... and 3 more problems"


# ------------------------------------------------------------------------------ public contract
HOSTILE = [
    b"", b"\xff\xfe\x00n\x00a", b"\x00" * 64, b"{" * 5000, b"- " * 5000, BILLION_LAUGHS.encode(),
    b"a: !!python/object/apply:os.system ['true']", b"a: &a [*a]", b"%YAML 9.9\n---\na: 1",
    b"a: \"\\ud800\"", b"a: 1e99999", b"a: -.inf", b"!!map [1]", b"? ? ? a", b"\t\t:", b"a: [1, 2",
]


@pytest.mark.parametrize("content", HOSTILE, ids=range(len(HOSTILE)))
def test_validate_file_never_raises_and_every_line_is_plain(write, content: bytes) -> None:
    path = write(content)
    lines = validate_file(path)
    assert lines
    for line in lines:
        assert line.startswith(f"{path}: ") or line.startswith("... and "), line
        assert "\n" not in line and "Traceback" not in line
    assert validate_file(write(MINIMAL, "ok.yaml")) == []


def test_loading_never_writes(write, tmp_path: Path, monkeypatch) -> None:
    files = [write(MINIMAL, "a.yaml"), write(BILLION_LAUGHS, "b.yaml"), write("x: [", "c.yaml")]
    before = sorted((p.name, p.stat().st_mtime_ns, p.stat().st_size) for p in tmp_path.iterdir())
    real_open = builtins.open

    def read_only_open(file, mode="r", *args, **kwargs):
        assert not set(str(mode)) & set("wax+"), f"opened {file} with mode {mode}"
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", read_only_open)
    for path in files:
        validate_file(path)
        validate_file(path, ["robot.max_speed=2"])
    monkeypatch.undo()
    after = sorted((p.name, p.stat().st_mtime_ns, p.stat().st_size) for p in tmp_path.iterdir())
    assert after == before


def test_main_validate_exit_codes_and_output(write, capsys) -> None:
    good, bad = write(MINIMAL, "good.yaml"), write(MINIMAL + "robto: 1\n", "bad.yaml")
    assert main_validate([str(good)]) == 0
    out, err = capsys.readouterr()
    assert out == f"{good}: ok\n" and err == ""
    assert main_validate([str(good), str(bad)]) == 2
    out, err = capsys.readouterr()
    assert out == f"{good}: ok\n"
    assert err.splitlines() and all(line.startswith(f"{bad}: ") for line in err.splitlines())
    assert main_validate(["--set", "robot.max_speed=-1", str(good)]) == 2
    assert "from --set robot.max_speed=-1" in capsys.readouterr().err
    assert main_validate(["--set=robot.max_speed=2", str(good)]) == 0
    capsys.readouterr()
    assert main_validate([]) == 2
    assert "usage" in capsys.readouterr().err
    assert main_validate(["--bogus", str(good)]) == 2


# issue 20 item 4: the name becomes the folder runs/NAME; a path in it wrote outputs elsewhere
@pytest.mark.parametrize("name", ["/abs/path", "../../../x", "..", ".", "a/b", "'a\\\\b'", "'a b'", "'x:y'"])
def test_name_is_an_identifier_not_a_path(write, name: str) -> None:
    path = write(MINIMAL)
    (line,) = problems(path, [f"name={name}"])
    assert_line(line, path, "name", "found ", "a name of letters, digits, '_', '-' and '.'")
    assert "no path separators" in line
    (line,) = problems(write(MINIMAL.replace("name: t\n", f"name: {name}\n")))
    assert "expected a name of letters" in line


def test_name_with_dots_dashes_and_digits_loads(write) -> None:
    assert load_scenario(write(MINIMAL.replace("name: t\n", "name: Plaza-2.v1_b\n"))).name == "Plaza-2.v1_b"
