"""The deploy file: a scenario's stack plus what a robot needs (topics, frames, transport, log).

    scenario: ../jppd_cbf_deployment.yaml   # relative to this file; its stack, rates, map
    set: [episode.time_limit=20]             # overrides, as jppd run --set
    plugins: [kalman, cbf]                   # the only plugins loaded besides the built-in one
                                             # (SAFETY.md rule 8); null: every installed one
    seed: 1000                               # component streams (and the simulated episode)
    transport: sim                           # sim (in process, default) | ros2 (Cyclone DDS)
    mode: realtime                           # realtime (deadlines) | lockstep (waits for each input)
    ros2: {domain_id: 0, interface: null}    # interface null: loopback only (SAFETY.md rule 9)
    topics: {scan: {name: /scan, type: sensor_msgs/msg/LaserScan}, ...}   # defaults: TOPICS
    frames: {map: map, odom: odom, base: base_link, scan: base_link}
    goal: null                               # [x, y] in the map frame; null: the goal topic
    log: runs/deploy/deploy.mcap             # null: no log
    max_cycles: null

``jppd deploy`` also takes a scenario file itself (every key above at its default). Problems
exit 2 with one line each, naming the file, the key, what was found and what was expected.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from jppd_core import config as sc_config
from jppd_core import errors
from jppd_core.deploy.robot_sim import Frames

# role -> (default topic, its one message type, direction); QoS in dds.QOS
TOPICS: dict[str, tuple[str, str]] = {
    "scan": ("/scan", "sensor_msgs/msg/LaserScan"),
    "odom": ("/odom", "nav_msgs/msg/Odometry"),
    "pose": ("/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped"),
    "goal": ("/goal_pose", "geometry_msgs/msg/PoseStamped"),
    "cmd_vel": ("/cmd_vel", "geometry_msgs/msg/Twist"),
    "plan": ("/plan", "nav_msgs/msg/Path"),
    "futures": ("/predicted_futures", "visualization_msgs/msg/MarkerArray"),
    "heartbeat": ("/cmd_vel_heartbeat", "std_msgs/msg/UInt64"),
}
KEYS = {"scenario", "set", "plugins", "seed", "transport", "mode", "ros2", "topics", "frames", "goal", "log", "max_cycles"}


@dataclass(frozen=True)
class DeployConfig:
    path: str  # the deploy file as given
    scenario_path: str
    scenario: sc_config.Scenario
    overrides: tuple[str, ...] = ()
    seed: int = 1000
    transport: str = "sim"
    mode: str = "realtime"
    domain_id: int = 0
    interface: str | None = None
    topics: dict[str, str] = field(default_factory=lambda: {k: v[0] for k, v in TOPICS.items()})
    frames: Frames = Frames()
    goal: tuple[float, float] | None = None
    log: str | None = None
    max_cycles: int | None = None
    plugins: tuple[str, ...] | None = None

    @property
    def lockstep(self) -> bool:
        return self.mode == "lockstep"


def _topic_name_ok(name: Any) -> bool:
    return isinstance(name, str) and name.startswith("/") and len(name) > 1 and " " not in name


def load_deploy(path: str, overrides: tuple[str, ...] = (), **cli: Any) -> DeployConfig:
    """Read and check a deploy file (or a scenario file); ``cli``: command-line values that win.

    Raises:
        errors.ConfigError: one line per problem.
    """
    from jppd_core.scenario_loading import load_scenario

    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except FileNotFoundError:
        raise errors.ConfigError(f"{path}: no such file; expected a deploy or scenario YAML file") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise errors.ConfigError(f"{path}{where}: not valid YAML; expected a mapping") from None
    if not isinstance(data, dict):
        raise errors.ConfigError(f"{path}: found {type(data).__name__}; expected a mapping")
    if "scenario" not in data:  # a scenario file itself
        data = {"scenario": str(p.name)}
    problems: list[str] = []
    for key in sorted(set(data) - KEYS):
        problems.append(f"{path}: {key}: unknown key; expected one of {', '.join(sorted(KEYS))}")
    for key, value in cli.items():
        if value is not None:
            data[key] = value
    scen_rel = data.get("scenario")
    if not isinstance(scen_rel, str):
        raise errors.ConfigError([*problems, f"{path}: scenario: found {scen_rel!r}; expected a scenario file path"])
    scen_path = Path(scen_rel) if Path(scen_rel).is_absolute() else p.parent / scen_rel
    sets = data.get("set") or []
    if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
        problems.append(f"{path}: set: found {sets!r}; expected a list of KEY=VALUE strings")
        sets = []
    try:
        scenario = load_scenario(scen_path, [*sets, *overrides])
    except errors.UserError as exc:
        raise errors.ConfigError([*problems, *exc.lines]) from None

    def choice(key: str, allowed: tuple[str, ...], default: str) -> str:
        value = data.get(key, default)
        if value not in allowed:
            problems.append(f"{path}: {key}: found {value!r}; expected one of {', '.join(allowed)}")
            return default
        return value

    transport = choice("transport", ("sim", "ros2"), "sim")
    mode = choice("mode", ("realtime", "lockstep"), "realtime")
    seed = data.get("seed", 1000)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        problems.append(f"{path}: seed: found {seed!r}; expected an integer >= 0")
        seed = 1000
    ros2 = data.get("ros2") or {}
    if not isinstance(ros2, dict):
        problems.append(f"{path}: ros2: found {ros2!r}; expected a mapping with domain_id, interface")
        ros2 = {}
    for key in sorted(set(ros2) - {"domain_id", "interface"}):
        problems.append(f"{path}: ros2.{key}: unknown key; expected domain_id or interface")
    domain_id = ros2.get("domain_id", 0)
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or not 0 <= domain_id <= 232:
        problems.append(f"{path}: ros2.domain_id: found {domain_id!r}; expected an integer 0-232 (ROS_DOMAIN_ID)")
        domain_id = 0
    interface = ros2.get("interface")
    if interface is not None and (not isinstance(interface, str) or not interface):
        problems.append(f"{path}: ros2.interface: found {interface!r}; expected an interface name or address, or null")
        interface = None

    topics = {k: v[0] for k, v in TOPICS.items()}
    given = data.get("topics") or {}
    if not isinstance(given, dict):
        problems.append(f"{path}: topics: found {given!r}; expected a mapping of role -> {{name, type}}")
        given = {}
    for role, spec in given.items():
        if role not in TOPICS:
            problems.append(f"{path}: topics.{role}: unknown topic role; expected one of {', '.join(TOPICS)}")
            continue
        if isinstance(spec, str):
            spec = {"name": spec}
        if not isinstance(spec, dict):
            problems.append(f"{path}: topics.{role}: found {spec!r}; expected {{name: /topic, type: {TOPICS[role][1]}}}")
            continue
        for key in sorted(set(spec) - {"name", "type"}):
            problems.append(f"{path}: topics.{role}.{key}: unknown key; expected name or type")
        name = spec.get("name")
        if not _topic_name_ok(name):
            problems.append(f"{path}: topics.{role}.name: found {name!r}; expected a topic name such as "
                            f"{TOPICS[role][0]} (absolute, no spaces)")
        else:
            topics[role] = name
        mtype = spec.get("type", TOPICS[role][1])
        if mtype != TOPICS[role][1]:
            problems.append(f"{path}: topics.{role}.type: found {mtype!r}; expected {TOPICS[role][1]} "
                            f"(the one message type this role carries)")
    dup = sorted({n for n in topics.values() if list(topics.values()).count(n) > 1})
    for n in dup:
        problems.append(f"{path}: topics: {n} is given to several roles; expected one topic per role")

    frames_in = data.get("frames") or {}
    if not isinstance(frames_in, dict):
        problems.append(f"{path}: frames: found {frames_in!r}; expected a mapping map/odom/base/scan -> frame id")
        frames_in = {}
    fr = {"map": "map", "odom": "odom", "base": "base_link"}
    for key in sorted(set(frames_in) - {"map", "odom", "base", "scan"}):
        problems.append(f"{path}: frames.{key}: unknown key; expected map, odom, base or scan")
    for key in ("map", "odom", "base", "scan"):
        value = frames_in.get(key, fr.get(key))
        if key == "scan" and value is None:
            value = fr["base"]
        if not isinstance(value, str) or not value or value.startswith("/"):
            problems.append(f"{path}: frames.{key}: found {value!r}; expected a frame id (no leading '/')")
            value = fr.get(key, "base_link")
        fr[key] = value
    if fr["scan"] != fr["base"]:
        problems.append(f"{path}: frames.scan: found {fr['scan']!r}, the base frame is {fr['base']!r}; expected the scan "
                        f"in the base frame (the runtime does no TF lookup)")
    if fr["map"] == fr["base"] or fr["odom"] == fr["base"]:
        problems.append(f"{path}: frames: the base frame {fr['base']!r} equals the map or odom frame; expected distinct frames")

    goal = data.get("goal")
    if goal is not None:
        w, h = scenario.world.size
        ok = isinstance(goal, list) and len(goal) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                               for v in goal)
        if not ok:
            problems.append(f"{path}: goal: found {goal!r}; expected [x, y] in the map frame, or null")
            goal = None
        elif not (0.0 <= goal[0] <= w and 0.0 <= goal[1] <= h):
            problems.append(f"{path}: goal: found [{goal[0]}, {goal[1]}]; expected a point inside the map "
                            f"[0, {w:g}] x [0, {h:g}]")
            goal = None
        else:
            goal = (float(goal[0]), float(goal[1]))
    plugins = data.get("plugins")
    if plugins is not None and (not isinstance(plugins, list) or not all(isinstance(x, str) and x for x in plugins)):
        problems.append(f"{path}: plugins: found {plugins!r}; expected a list of plugin (entry point) names, or null")
        plugins = None
    log = data.get("log")
    if log is not None and (not isinstance(log, str) or not log.endswith(".mcap")):
        problems.append(f"{path}: log: found {log!r}; expected a file name ending in .mcap, or null")
        log = None
    max_cycles = data.get("max_cycles")
    if max_cycles is not None and (isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1):
        problems.append(f"{path}: max_cycles: found {max_cycles!r}; expected a positive integer or null")
        max_cycles = None
    if problems:
        raise errors.ConfigError(problems)
    return DeployConfig(path=str(path), scenario_path=str(scen_path), scenario=scenario,
                        overrides=tuple([*sets, *overrides]), seed=int(seed), transport=transport, mode=mode,
                        domain_id=int(domain_id), interface=interface, topics=topics,
                        frames=Frames(fr["map"], fr["odom"], fr["base"], fr["scan"]), goal=goal, log=log,
                        max_cycles=max_cycles, plugins=tuple(plugins) if plugins is not None else None)
