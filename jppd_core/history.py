"""The recorded history of one episode: what metrics, figures and recordings read.

Everything is in the world frame. Index ``t`` runs over control cycles: state arrays have T + 1
rows (the state at the start of each cycle and the final state), per-cycle arrays have T rows.
The counterfactual twin (the same episode without the robot) is stored beside the robot run; it
runs to the time limit, so its arrays may be longer.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class ParticipantTrace:
    """Participant states over one run. ``active`` is False before spawn and after leaving."""

    positions: np.ndarray  # (T + 1, N, 2) [m]
    velocities: np.ndarray  # (T + 1, N, 2) [m/s]
    active: np.ndarray  # (T + 1, N) bool


@dataclass
class PredictionRecord:
    """One cycle's participant forecast, in the world frame, for closed-loop ADE/FDE."""

    step: int  # control cycle index at which it was made
    ids: np.ndarray  # (N,) participant ids (index into the participant arrays)
    trajectories: np.ndarray  # (M, N, K, 2) [m]
    weights: np.ndarray  # (M,)


@dataclass
class TrackRecord:
    """One cycle's tracker output in the world frame, to score the tracker against ground truth."""

    step: int  # control cycle index
    stamp: float  # [s] Tracks.stamp (older than the cycle when the tracker froze)
    ids: np.ndarray  # (N,) track ids (the tracker's own; ground_truth uses participant ids)
    positions: np.ndarray  # (N, 2) [m]
    velocities: np.ndarray  # (N, 2) [m/s]


@dataclass
class EpisodeHistory:
    """One episode, as recorded by the closed loop."""

    scenario: str
    family: str
    episode_seed: int
    planner: str
    control_period: float  # [s]
    substeps: int
    time_limit: float  # [s]
    # --- robot
    robot_radius: float  # [m]
    max_speed: float  # [m/s]
    max_accel: float  # [m/s^2]
    start: np.ndarray  # (2,) [m]
    goal: np.ndarray  # (2,) [m]
    goal_tolerance: float  # [m]
    shortest_path_m: float  # shortest collision-free path on the static map [m]
    times: np.ndarray  # (T + 1,) [s]
    robot_positions: np.ndarray  # (T + 1, 2) [m]
    robot_velocities: np.ndarray  # (T + 1, 2) [m/s]
    robot_headings: np.ndarray  # (T + 1,) [rad]
    # --- participants (index i is the participant id)
    participant_radii: np.ndarray  # (N,) [m]
    participant_pref_speeds: np.ndarray  # (N,) [m/s]
    participant_classes: tuple[str, ...]
    participant_reactive: np.ndarray  # (N,) bool (False for scripted obstacles)
    participants: ParticipantTrace
    twin: ParticipantTrace | None  # counterfactual twin, None if not computed
    # --- clearances at physics resolution (closest approach within every substep of the cycle)
    min_clearance_per_cycle: np.ndarray  # (T, N) [m], +inf where inactive
    min_static_clearance_per_cycle: np.ndarray  # (T,) [m]
    # --- commands and safety filter (world frame velocities)
    nominal_commands: np.ndarray  # (T, 3) [m/s, m/s, rad/s]
    executed_commands: np.ndarray  # (T, 3) after the filter and actuator limits
    filter_status: list[str]  # (T,) FilterResult.status per cycle
    filter_slack: np.ndarray  # (T,)
    # --- outcome
    outcome: str  # "success" | "collision" | "timeout"
    collision_time: float | None = None  # [s]
    collision_with: str | None = None  # "participant:<id>" or "static"
    robot_at_fault: bool | None = None
    # [m/s] the executed velocity's component toward what was touched (negative: moving away);
    # robot_at_fault is this above metrics.at_fault_speed
    collision_toward_speed: float | None = None
    fallbacks: dict[str, int] = field(default_factory=dict)  # kind -> count
    # participants a stage saw but left out (a planner's or filter's fixed slots full), from its
    # per-cycle ``diagnostics["dropped_agents"]``: stage -> sum over cycles (participant-cycles)
    # and stage -> most in one cycle; only stages that report the count appear
    dropped_agents: dict[str, int] = field(default_factory=dict)
    dropped_agents_max: dict[str, int] = field(default_factory=dict)
    # cycles whose nominal command was not the planner's own plan (it failed, gave non-finite
    # output, or declared its fallback); equal to ``steps`` when it never planned
    planner_fallback_cycles: int = 0
    events: list[dict[str, Any]] = field(default_factory=list)  # {t, kind, detail}
    predictions: list[PredictionRecord] = field(default_factory=list)
    # wall-clock seconds per stage per cycle; timings are kept apart from deterministic results
    latencies: dict[str, np.ndarray] = field(default_factory=dict)  # stage -> (T,) [s]
    # the safety filter's output (FilterResult.command, world frame) before actuator limits, so
    # ``filter_interventions`` counts what the filter changed and not what the actuator clipped;
    # None when not recorded (metrics then fall back to executed_commands on non-"pass" cycles)
    filtered_commands: np.ndarray | None = None  # (T, 3) [m/s, m/s, rad/s]
    # the planner's trajectory of each cycle in the world frame, for recordings and figures
    planned_trajectories: list[np.ndarray] = field(default_factory=list)  # (T,) of (K, 2) [m]
    tracker: str = "ground_truth"  # registered name of the tracker that produced ``tracks``
    tracks: list[TrackRecord] = field(default_factory=list)  # one per cycle
    # a joint sampler's robot rows of all M samples per cycle (world frame), for figures;
    # empty for planners that do not sample (``Plan.robot_samples``)
    plan_samples: list[np.ndarray] = field(default_factory=list)  # (T,) of (M, K, 2) [m]
    # what the robot could see each cycle: ids of participants detected (range + line of sight)
    visible_ids: list[np.ndarray] = field(default_factory=list)  # (T,) of (n_t,) int

    @property
    def steps(self) -> int:
        return int(self.nominal_commands.shape[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])


def history_digest(h: "EpisodeHistory") -> str:
    """sha256 over every recorded field of an EpisodeHistory except wall-clock latencies."""
    m = hashlib.sha256()

    def feed(v: Any) -> None:  # the same value always feeds the same bytes
        if isinstance(v, np.ndarray):
            m.update(str((v.shape, v.dtype)).encode())
            m.update(np.ascontiguousarray(v).tobytes())
        elif isinstance(v, dict):
            for k in sorted(v, key=str):
                m.update(repr(k).encode())
                feed(v[k])
        elif isinstance(v, (list, tuple)):
            m.update(b"[")
            for x in v:
                feed(x)
            m.update(b"]")
        elif hasattr(v, "__dict__"):
            feed(vars(v))
        else:
            m.update(repr(v).encode())

    feed({k: v for k, v in vars(h).items() if k != "latencies"})
    return m.hexdigest()
