"""Drawing an episode's participants at reset: who, where, when, and every random decision.

Each participant draws from its own stream (``participant/<id>``) and every random decision it
will take (goals, pauses, spawn time) is drawn here, as a schedule, never in response to state
(EVALUATION.md, counterfactual twin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jppd_core import config
from jppd_core.sim.geometry import swept_static_clearances
from jppd_core.sim.recorded import RecordedStreams, streams_from_config
from jppd_core.sim.scripted import ScriptedObstacles, draw_scripted
from jppd_core.streams import stream, stream_int
from jppd_core.types import StaticMap

GOALS_PER_PARTICIPANT = 16  # pre-drawn goal sequence for at_goal: new_goal
MAX_TRIES = 200


@dataclass(frozen=True)
class ParticipantSpecs:
    """Every participant of an episode (reactive first, then recorded, scripted last). Index = id."""

    classes: tuple[str, ...]  # (N,)
    behaviours: tuple[str, ...]  # (N,) behaviour, or "scripted"
    motion_models: tuple[str, ...]  # (N,) "orca" | "social_force" | "recorded" | "scripted"
    at_goal: tuple[str, ...]  # (N,) "leave" | "new_goal" | "stop"
    radii: np.ndarray  # (N,) [m]
    pref_speeds: np.ndarray  # (N,) [m/s]
    max_speeds: np.ndarray  # (N,) [m/s] room above the preferred speed to avoid others
    reactive: np.ndarray  # (N,) bool
    inattentive: np.ndarray  # (N,) bool: ignores the robot
    fov: np.ndarray  # (N,) [rad] full field of view
    sensing_range: np.ndarray  # (N,) [m]
    yield_distance: np.ndarray  # (N,) [m] extra room kept to the robot by yielding participants
    spawn_times: np.ndarray  # (N,) [s]
    starts: np.ndarray  # (N, 2) [m]
    goals: tuple[np.ndarray, ...]  # each (G, 2) [m]: waypoints then goals, visited in order
    pauses: tuple[np.ndarray, ...]  # each (P, 2) [s] absolute [begin, end) pause windows
    groups: np.ndarray  # (N,) int group id, -1 when alone
    waypoint_counts: np.ndarray  # (N,) int, leading entries of ``goals`` that are waypoints
    scripted: ScriptedObstacles | None  # motion of the scripted rows (the last ``scripted_count``)
    scripted_count: int
    recorded: RecordedStreams | None = None  # the recorded rows, just before the scripted ones
    recorded_count: int = 0

    @property
    def count(self) -> int:
        return len(self.classes)


def _uniform_in(rng: np.random.Generator, rect: config.Rect) -> np.ndarray:
    lo, hi = np.array(rect.min), np.array(rect.max)
    return lo + rng.random(2) * (hi - lo)


def _free_point(rng, rect, radius, keep_clear, static_map, taken) -> np.ndarray:
    """A uniform point in ``rect`` clear of the keep-clear discs, props and earlier spawns.

    Draw k is tried k-th; up to ``MAX_TRIES`` are tried and the draw after the last failure is
    accepted untested (a crowded rectangle: pymunk separates overlaps). Candidates are drawn and
    screened in blocks, then the generator is rewound and advanced by exactly the draws the
    one-at-a-time loop makes, so the result and the stream's state are those of that loop.
    """
    lo, hi = np.array(rect.min), np.array(rect.max)
    state = rng.bit_generator.state
    done = 0  # draws screened so far
    for block in (8, MAX_TRIES + 1 - 8):
        cand = lo + rng.random((block, 2)) * (hi - lo)  # row k equals the (done + k)-th _uniform_in
        tried = cand[: max(0, min(block, MAX_TRIES - done))]
        k = _first_free(tried, radius, keep_clear, static_map, taken)
        if k is not None or done + block > MAX_TRIES:
            used = done + (k + 1 if k is not None else block)
            rng.bit_generator.state = state
            rng.random((used, 2))  # the draws the loop made
            return cand[k if k is not None else block - 1].copy()
        done += block
    raise AssertionError("unreachable")


def _first_free(p: np.ndarray, radius: float, keep_clear, static_map: StaticMap, taken) -> int | None:
    """Index of the first of the points ``p`` (K, 2) that passes the spawn tests, or None.

    A vectorised screen (with a 1e-9 m margin against rounding) leaves the candidates that can
    pass; each of those, in order, then takes the exact one-point tests.
    """
    if not len(p):
        return None
    static_ok = swept_static_clearances(p, p, radius, static_map) > 0.05
    maybe = static_ok.copy()
    for c, r in keep_clear:
        d = p - np.asarray(c, dtype=float)
        maybe &= np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) >= r + radius - 1e-9
    if taken and maybe.any():
        q = np.array([t[0] for t in taken], dtype=float).reshape(-1, 2)
        rq = np.array([t[1] for t in taken], dtype=float)
        dx = p[:, 0, None] - q[None, :, 0]
        dy = p[:, 1, None] - q[None, :, 1]
        maybe &= np.all(np.sqrt(dx * dx + dy * dy) >= radius + rq[None, :] + 0.1 - 1e-9, axis=1)
    for k in np.flatnonzero(maybe):
        pk = p[k]
        ok = all(np.linalg.norm(pk - c) >= r + radius for c, r in keep_clear)
        ok = ok and bool(static_ok[k])
        ok = ok and all(np.linalg.norm(pk - q) >= radius + rq + 0.1 for q, rq in taken)
        if ok:
            return int(k)
    return None


def _band(rng: np.random.Generator, band: tuple[float, float]) -> float:
    return float(band[0] + rng.random() * (band[1] - band[0]))


def _pause_schedule(rng, pop: config.Population, horizon: float) -> np.ndarray:
    if pop.behaviour != "stop_go":
        return np.zeros((0, 2))
    windows, t = [], _band(rng, pop.stop_interval_s)
    while t < horizon:
        d = _band(rng, pop.pause_s)
        windows.append((t, t + d))
        t += d + _band(rng, pop.stop_interval_s)
    return np.array(windows, dtype=float).reshape(-1, 2)


def _append_timed_row(rows: dict[str, list], cls: str, model: str, at_goal: str, radius: float,
                      start: np.ndarray) -> None:
    """One participant row driven by time, not forces (scripted or recorded): it neither sees,
    plans nor yields, so its perception and preference fields are zero."""
    rows["classes"].append(cls)
    rows["behaviours"].append(model)
    rows["motion_models"].append(model)
    rows["at_goal"].append(at_goal)
    rows["radii"].append(radius)
    for key in ("pref_speeds", "max_speeds", "fov", "sensing_range", "yield_distance", "spawn_times"):
        rows[key].append(0.0)
    rows["inattentive"].append(True)
    rows["starts"].append(start)
    rows["goals"].append(np.zeros((0, 2)))
    rows["pauses"].append(np.zeros((0, 2)))
    rows["groups"].append(-1)
    rows["waypoint_counts"].append(0)


def draw_participants(
    scenario: config.Scenario,
    episode_seed: int,
    keep_clear: list[tuple[np.ndarray, float]],
    static_map: StaticMap,
    horizon: float,
) -> ParticipantSpecs:
    """Draw every reactive participant of ``scenario`` and the scripted obstacles' seed.

    ``keep_clear`` lists (centre, radius) discs (the robot's start and goal) no one spawns in;
    ``horizon`` [s] is how far ahead schedules are drawn (the time limit plus warm-up).
    """
    rows: dict[str, list] = {k: [] for k in (
        "classes", "behaviours", "motion_models", "at_goal", "radii", "pref_speeds", "max_speeds",
        "inattentive", "fov", "sensing_range", "yield_distance", "spawn_times", "starts", "goals",
        "pauses", "groups", "waypoint_counts")}
    taken: list[tuple[np.ndarray, float]] = []
    next_group = 0
    pid = 0
    for p_index, pop in enumerate(scenario.participants.populations):
        group_of = np.full(pop.count, -1)
        group_anchor: dict[int, tuple[np.ndarray, list[np.ndarray], float, float]] = {}
        if pop.behaviour == "group":
            grng = stream(episode_seed, f"population/{p_index}/groups")
            k = 0
            while k < pop.count:
                size = int(grng.integers(pop.group_size[0], pop.group_size[1] + 1))
                group_of[k : k + size] = next_group
                next_group += 1
                k += size
        for k in range(pop.count):
            rng = stream(episode_seed, f"participant/{pid}")
            radius = _band(rng, pop.radius_band())
            speed = _band(rng, pop.speed_band())
            inattentive = bool(rng.random() < pop.inattentive_share)
            if pop.motion_model == "mixed":
                model = "social_force" if rng.random() < pop.social_force_share else "orca"
            else:
                model = pop.motion_model
            spawn = _band(rng, pop.spawn_time)
            goal_seq = [np.array(w, dtype=float) for w in pop.waypoints]
            g = int(group_of[k])
            if g >= 0 and g in group_anchor:
                # Group members share the first member's route and pace, with a fixed offset.
                anchor, anchor_goals, speed, spawn = group_anchor[g]
                start = _free_point(rng, _around(anchor, 0.9), radius, keep_clear, static_map, taken)
                offset = start - anchor
                goal_seq = [q + offset for q in anchor_goals]
            else:
                start = _free_point(rng, pop.start, radius, keep_clear, static_map, taken)
                rects = (pop.goal, pop.start)
                goal_seq += [_uniform_in(rng, rects[j % 2]) for j in range(GOALS_PER_PARTICIPANT)]
                if g >= 0:
                    group_anchor[g] = (start, goal_seq, speed, spawn)
            taken.append((start, radius))
            rows["classes"].append(pop.participant_class)
            rows["behaviours"].append(pop.behaviour)
            rows["motion_models"].append(model)
            rows["at_goal"].append(pop.at_goal)
            rows["radii"].append(radius)
            rows["pref_speeds"].append(speed)
            rows["max_speeds"].append(min(1.3 * speed, pop.speed_band()[1] * 1.2) if speed > 0 else 0.0)
            rows["inattentive"].append(inattentive)
            rows["fov"].append(np.deg2rad(pop.fov_deg))
            rows["sensing_range"].append(pop.sensing_range)
            rows["yield_distance"].append(pop.yield_distance if pop.behaviour == "yielding" else 0.0)
            rows["spawn_times"].append(spawn)
            rows["starts"].append(start)
            rows["goals"].append(np.array(goal_seq, dtype=float).reshape(-1, 2))
            rows["pauses"].append(_pause_schedule(rng, pop, horizon))
            rows["groups"].append(g)
            rows["waypoint_counts"].append(len(pop.waypoints))
            pid += 1
    recorded = None
    if scenario.participants.recorded is not None:
        warmup = scenario.episode.history_steps * scenario.episode.control_period
        recorded = streams_from_config(scenario.participants.recorded, -warmup, horizon - warmup)
        pos0, _, _ = recorded.state(-warmup)
        for k in range(recorded.count):
            _append_timed_row(rows, "pedestrian", "recorded", "leave", float(scenario.participants.recorded.radius), pos0[k])
    cfg = scenario.participants.scripted
    scripted = None
    if cfg.count:
        w, h = scenario.world.size
        region = cfg.region
        bounds = (region.min[0], region.min[1], region.max[0], region.max[1]) if region else (0.5, 0.5, w - 0.5, h - 0.5)
        scripted = draw_scripted(stream_int(episode_seed, "scripted"), cfg, bounds, cfg.count, keep_clear)
        # Keep-clear holds at t = 0; the warm-up before it continues each motion backwards.
        pos0, _ = scripted.state(-scenario.episode.history_steps * scenario.episode.control_period)
        for k in range(cfg.count):
            _append_timed_row(rows, "obstacle", "scripted", "stop", float(scripted.radii[k]), pos0[k])
    n = len(rows["classes"])
    return ParticipantSpecs(
        classes=tuple(rows["classes"]),
        behaviours=tuple(rows["behaviours"]),
        motion_models=tuple(rows["motion_models"]),
        at_goal=tuple(rows["at_goal"]),
        radii=np.array(rows["radii"], dtype=float),
        pref_speeds=np.array(rows["pref_speeds"], dtype=float),
        max_speeds=np.array(rows["max_speeds"], dtype=float),
        reactive=np.array([m not in ("scripted", "recorded") for m in rows["motion_models"]], dtype=bool),
        inattentive=np.array(rows["inattentive"], dtype=bool),
        fov=np.array(rows["fov"], dtype=float),
        sensing_range=np.array(rows["sensing_range"], dtype=float),
        yield_distance=np.array(rows["yield_distance"], dtype=float),
        spawn_times=np.array(rows["spawn_times"], dtype=float),
        starts=np.array(rows["starts"], dtype=float).reshape(n, 2),
        goals=tuple(rows["goals"]),
        pauses=tuple(rows["pauses"]),
        groups=np.array(rows["groups"], dtype=int),
        waypoint_counts=np.array(rows["waypoint_counts"], dtype=int),
        scripted=scripted,
        scripted_count=cfg.count,
        recorded=recorded,
        recorded_count=recorded.count if recorded is not None else 0,
    )


def _around(p: np.ndarray, half: float) -> config.Rect:
    return config.Rect(min=(p[0] - half, p[1] - half), max=(p[0] + half, p[1] + half))
