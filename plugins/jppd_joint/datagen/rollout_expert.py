"""The teacher that does not freeze: strategies tried in the real ``World`` before they are chosen.

The batched expert (``expert.PrivilegedExpert``) predicts the participants with a simple model of
its own; in a bottleneck it expects oncoming walkers to keep walking while they in fact wait for
the robot, so both wait (0 of 378 corridor training episodes reached the goal). This teacher asks
the simulator instead: where people are near, or the robot has stalled, it copies the world
(``World.snapshot``), plays each of a few closed-loop strategies for ``horizon`` cycles against the
reactive participants exactly as they will answer, scores where each ends, restores the world and
follows the best one for ``commit_cycles`` cycles. Elsewhere it is the batched expert.

Strategies (each a closed-loop controller of the robot, re-evaluated every cycle):

* ``cautious``: the batched expert as it is;
* ``assertive``: the batched expert with people assumed to yield (small social weight and margin);
* ``route``: drive along the static shortest path at full speed, braking only for someone in the
  robot's way within ``block_distance``;
* ``pass``: drive along the route in the lateral lane (within ``pass_width``) that keeps the most
  room to the people ahead, slower while that room is under ``pass_room`` (a walker standing in
  a corridor is passed, not waited for);
* ``mpc_cv``: the registered ``mpc_cv`` planner on the world's ground-truth tracks with
  constant-velocity forecasts, re-solved every ``mpc_every`` cycles and followed in between; it
  costs about 20 times a cheap strategy, so it is tried only when no cheap one is collision-free
  and gets ``good_progress`` closer to the goal;
* ``yield``: step up to ``yield_offset`` to the roomier side of the route, then stand;
* ``back_off`` (only after a stall): retreat along the route (following it back around props, not
  in a straight line through them), step aside and stand, so that people blocked by the robot (a
  cart that yields to it, the walkers behind the cart) can pass;
* ``stand``: stand still; taken instead of a back-off whose rollout collides.

Score of a rollout [m]: the route distance left to the goal at its end, plus ``w_collision`` if it
collides (``w_fault`` more when the robot was moving toward what it touched), plus ``w_close``
per cycle closer than ``close_margin`` to a participant, plus ``w_others`` x the participants'
summed distance to their current targets (so letting blocked people pass counts). A deadlock
breaker: after ``stall_s`` of standing still, or of getting less than ``progress_step`` closer to
the goal, near people, ``yield`` gives way to ``back_off`` and the rollouts look
``stall_horizon`` cycles ahead; if no collision-free strategy then moves the robot
``min_progress`` closer to the goal, or ``deadlock_s`` have passed without real progress, it backs
off, ``back_distance`` times the number of deadlocks so far (at most ``max_back``), and stands
there until a forward strategy's rollout over ``stall_horizon`` gets ``clear_progress`` past the
point of the deadlock without a collision (at most ``max_hold_s``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from jppd_core.adapters import trajectory_to_command
from jppd_core.errors import ComponentFailure
from jppd_core.shortest_path import closest_on_polyline, point_segment_distance, segment_distance, shortest_path
from jppd_core.types import Command, Forecast, Frame2D, Observation, Plan, Tracks

from .expert import ExpertParams, PrivilegedExpert, static_clearance

STRATEGIES = ("cautious", "assertive", "route", "pass", "mpc_cv", "yield", "back_off", "stand")
WAITING = ("yield",)
EXPENSIVE = ("mpc_cv",)  # tried only when no cheap strategy is safe and gets ``good_progress`` on
REPLAY_TOLERANCE = 1e-6  # [m] a followed rollout is left once the robot is this far from it
Step = tuple[np.ndarray, float, np.ndarray]  # world velocity (2,) [m/s], yaw rate [rad/s], robot position before (2,) [m]



@dataclass(frozen=True)
class RolloutParams:
    """When to deliberate, how far to look, and how to score (lengths [m], times [s])."""

    horizon: int = 40  # [cycles] rollout length (4 s at 0.1 s): long enough to see a jam in a gap
    stall_horizon: int = 50  # [cycles] after a stall: long enough to see a back-off pay off
    commit_cycles: int = 10  # [cycles] the chosen strategy is followed this long before the next look
    conflict_range: float = 1.5  # [m] a participant this close (edge to edge) triggers deliberation
    stall_speed: float = 0.15  # [m/s] below this the robot counts as standing
    stall_s: float = 3.0  # [s] standing this long near people disables waiting strategies
    w_collision: float = 40.0  # [m] a collision in the rollout
    w_fault: float = 40.0  # [m] more when the robot moved toward what it touched
    fault_speed: float = 0.05  # [m/s] toward-speed above which the robot is at fault
    w_close: float = 0.3  # [m per cycle] closer than close_margin to a participant
    close_margin: float = 0.1  # [m] edge to edge
    block_distance: float = 0.9  # [m] ``route`` brakes for a participant this far ahead in its path
    yield_offset: float = 0.5  # [m] sideways step of the yield strategies
    pass_width: float = 0.8  # [m] lateral lanes of ``pass``: up to this far either side
    pass_room: float = 0.3  # [m] edge-to-edge room under which ``pass`` slows to half speed
    back_distance: float = 2.5  # [m] retreat of ``back_off`` along the route, per deadlock (a yielding
    # cart stands while the robot is within half its yield distance, 2 m for the default 4 m)
    max_back: float = 5.0  # [m]
    clear_progress: float = 1.0  # [m] progress past the deadlock's point that ends its back-off
    max_hold_s: float = 12.0  # [s]
    min_progress: float = 0.3  # [m] route progress a safe rollout must show to count as a way out
    progress_step: float = 0.5  # [m] real route progress that resets the no-progress clock
    deadlock_s: float = 10.0  # [s] this long near people without ``progress_step`` of real progress
    # is a deadlock whatever the rollouts promise (a robot jiggling in a gap that the people
    # beyond wait to use: each look finds a little progress that the next look undoes)
    w_others: float = 0.3  # [-] weight of the participants' distance to their targets
    good_progress: float = 1.0  # [m] route progress over a rollout that makes the expensive strategies unnecessary
    mpc_every: int = 3  # [cycles] the mpc_cv strategy re-solves this often and follows its plan between
    prefer_cautious: float = 0.05  # [m] ties go to the batched expert (smoother data)
    # rollouts only where the batched expert stalls: near people and slow, a narrowing ahead, a
    # rollout's plan being followed, or a back-off (elsewhere the batched expert does well, cheaply)
    slow_fraction: float = 0.6  # [-] of the speed limit, below which the robot counts as slowed
    narrow_width: float = 1.4  # [m] free width across the route under which it is a narrowing
    # (the 1.8 m corridor is not one; its 1.05 m trolley gap and the bin's 1.2 m are)
    narrow_lookahead: float = 3.0  # [m] along the route
    look_ttc: float = 2.0  # [s] someone this close to contact at the current velocities (blind corner 1004:
    # the batched expert drove at full speed into a walker stepping out, 0.7 m away 0.7 s before)
    switch_margin: float = 0.3  # [m] a new strategy must beat the current one by this much


def passage_width(points: np.ndarray, normals: np.ndarray, static_map: Any, reach: float = 2.0,
                  step: float = 0.05) -> np.ndarray:
    """(P,) [m] free width across each of ``points`` (P, 2) along its unit ``normals`` (P, 2): the
    distance to the first wall or prop on either side (each side at most ``reach``), summed."""
    d = np.arange(step, reach + 1e-9, step)  # (D,)
    total = np.zeros(len(points))
    for side in (1.0, -1.0):
        probe = points[:, None] + side * d[None, :, None] * normals[:, None]  # (P, D, 2)
        blocked = static_clearance(probe.reshape(-1, 2), static_map.edges, static_map.discs).reshape(probe.shape[:2]) < step
        first = np.where(blocked.any(1), blocked.argmax(1), len(d) - 1)
        total += d[first]
    return total


class RouteCostToGo:
    """Route distance [m] to the goal from a point: via the visible vertex of the shortest path."""

    def __init__(self, static_map: Any, start: np.ndarray, goal: np.ndarray, radius: float,
                 bounds: tuple[float, float, float, float]):
        path = shortest_path(static_map, start, goal, radius, bounds)
        self.vertices = np.asarray(path if path is not None else np.stack([start, goal]), dtype=float)
        seg = np.linalg.norm(np.diff(self.vertices, axis=0), axis=1)
        self.to_goal = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])  # (M,) from each vertex
        self.static_map = static_map

    def __call__(self, p: np.ndarray) -> float:
        """Shortest distance from ``p`` via a path vertex in line of sight (walls and props)."""
        return self._via(p)[1]

    def _via(self, p: np.ndarray, min_gap: float = 0.0) -> tuple[int | None, float]:
        """(index, route distance [m]) of the visible vertex at least ``min_gap`` away that gives the
        shortest route from ``p``; (None, the shortest route ignoring walls) when none is visible."""
        d = np.linalg.norm(self.vertices - p, axis=1) + self.to_goal
        for i in np.argsort(d):
            if self._visible(p, self.vertices[i]) and np.linalg.norm(self.vertices[i] - p) >= min_gap:
                return int(i), float(d[i])
        return None, float(d.min())

    def _visible(self, a: np.ndarray, b: np.ndarray) -> bool:
        """The segment a-b crosses no wall or polygon edge and keeps 2 cm from them and the discs."""
        sm = self.static_map
        edges, discs = np.asarray(sm.edges), np.asarray(sm.discs).reshape(-1, 3)
        if len(edges) and float(np.min(segment_distance(a, b, edges[:, 0], edges[:, 1]))) <= 0.02:
            return False
        return not (len(discs) and np.any(point_segment_distance(discs[:, :2], a, b) <= discs[:, 2] + 0.02))

    def arc_to_goal(self, p: np.ndarray) -> float:
        """[m] distance along the route to the goal from ``p``'s closest route point."""
        i, t, _ = closest_on_polyline(self.vertices, p)
        return float(self.to_goal[i + 1] + (1.0 - t) * float(np.linalg.norm(self.vertices[i + 1] - self.vertices[i])))

    def behind(self, p: np.ndarray, distance: float) -> np.ndarray:
        """The route point ``distance`` back toward the start from ``p``'s closest route point."""
        return self.point_at(self.arc_to_goal(p) + distance)

    def point_at(self, along: float) -> np.ndarray:
        """(2,) the route point ``along`` [m] from the goal (the start beyond the route's length)."""
        along = max(float(along), 0.0)
        j = int(np.searchsorted(-self.to_goal, -along))  # first vertex at most ``along`` from the goal
        if j == 0:
            return self.vertices[0].copy()
        seg = self.to_goal[j - 1] - self.to_goal[j]
        f = (along - self.to_goal[j]) / max(seg, 1e-12)
        return self.vertices[j] + f * (self.vertices[j - 1] - self.vertices[j])

    def direction(self, p: np.ndarray) -> np.ndarray:
        """(2,) unit vector from ``p`` toward the next visible route vertex."""
        i, _ = self._via(p, min_gap=0.05)
        v = self.vertices[-1 if i is None else i] - p
        return v / max(float(np.linalg.norm(v)), 1e-9)


class RolloutExpert(PrivilegedExpert):
    """The batched expert, overruled by real-world rollouts of a few strategies near people."""

    def __init__(self, context: Any, params: ExpertParams | None = None,
                 rollout: RolloutParams | None = None):
        self.rollout = rollout or RolloutParams()
        super().__init__(context, params)
        self._assertive = replace(self.params, w_social=0.5, margin=0.05)  # people assumed to yield

    def reset(self, seed: int) -> None:
        super().reset(seed)
        self._route: RouteCostToGo | None = None
        self._strategy = "cautious"
        self._left = 0
        self._stalled_s = 0.0
        self._mark_left = math.inf  # route distance [m] when the no-progress clock last restarted
        self._no_progress_s = 0.0
        self._deadlocks = 0
        self._mpc: Any = getattr(self, "_mpc", None)  # built on first use (casadi), kept across episodes
        self._back_spot: np.ndarray | None = None  # set while backing off from a deadlock
        self._back_arc = 0.0  # [m] route distance to the goal of the back-off point
        self._held_s = 0.0
        self.deliberations = 0
        self.continued = 0  # deliberations that kept the plan being followed
        self.replay_misses = 0  # followed rollouts the world departed from
        self.deliberation_s = 0.0  # [s] wall time spent in rollouts
        self._plan_steps: list[Step] | None = None  # the chosen rollout's steps, followed exactly
        self._plan_at = 0
        self._recorded: list[Step] = []  # the steps of the last rollout scored
        self.counts = {s: 0 for s in STRATEGIES}

    # ----------------------------------------------------------------------- strategies
    def _controller(self, name: str, world: Any) -> Callable[[Any], tuple[np.ndarray, float]]:
        """A fresh closed-loop controller: world -> (world-frame velocity (2,), yaw rate)."""
        lim = self.context.robot
        if name in ("cautious", "assertive"):
            expert = PrivilegedExpert(self.context, self.params if name == "cautious" else self._assertive)
            state = {"plan": None, "age": 0}

            def batched(w: Any) -> tuple[np.ndarray, float]:
                if state["plan"] is None or state["age"] >= self.params.replan_every:
                    state["plan"], _ = expert.choose(w)
                    state["age"] = 0
                else:
                    state["plan"] = np.concatenate([state["plan"][1:], state["plan"][-1:]])
                state["age"] += 1
                return self._follow(w, state["plan"])
            return batched
        if name == "route":
            def route(w: Any) -> tuple[np.ndarray, float]:
                pos = w.robot_position
                direction = self._route.direction(pos)
                speed = self._capped_speed(pos, lim.max_speed)
                if self._blocked(w, direction):
                    speed = 0.0
                return self._drive(w, direction * speed)
            return route
        if name == "pass":
            return self._pass
        if name == "mpc_cv":
            return self._mpc_controller()
        if name == "back_off":
            return self._back_off()
        if name == "stand":
            return lambda w: self._drive(w, np.zeros(2))
        spot = self._aside(world.robot_position.copy(), world)
        return self._go_to(spot)

    def _aside(self, spot: np.ndarray, world: Any) -> np.ndarray:
        """``spot`` moved up to ``yield_offset`` to the roomier side of the route (room to pass)."""
        d = self._route.direction(spot)
        normal = np.array([-d[1], d[0]])
        return max((self._free_spot(spot, side * normal, world) for side in (1.0, -1.0)),
                   key=lambda p: float(np.linalg.norm(p - spot)))

    def _go_to(self, spot: np.ndarray) -> Callable[[Any], tuple[np.ndarray, float]]:
        """A controller that drives to ``spot`` (slowing on arrival) and stands there."""
        max_speed = 0.6 * self.context.robot.max_speed

        def go_to(w: Any) -> tuple[np.ndarray, float]:
            to = spot - w.robot_position
            dist = float(np.linalg.norm(to))
            speed = min(max_speed, 2.0 * dist)
            return self._drive(w, to / max(dist, 1e-9) * speed if dist > 0.03 else np.zeros(2))
        return go_to

    def _back_off(self) -> Callable[[Any], tuple[np.ndarray, float]]:
        """Back along the route to ``_back_arc`` from the goal, then to the aside ``_back_spot``."""
        aside = self._go_to(self._back_spot)
        speed = 0.6 * self.context.robot.max_speed

        def back(w: Any) -> tuple[np.ndarray, float]:
            pos = w.robot_position
            if self._route.arc_to_goal(pos) >= self._back_arc - 0.2:
                return aside(w)
            to = self._route.behind(pos, 0.8) - pos  # a point a little farther back along the route
            return self._drive(w, to / max(float(np.linalg.norm(to)), 1e-9) * speed)
        return back

    def _mpc_controller(self) -> Callable[[Any], tuple[np.ndarray, float]]:
        """``mpc_cv`` driven from the world's own sensing through a fresh ground-truth tracker."""
        from jppd_core.config import ComponentSpec
        from jppd_core.registry import default_registry

        if self._mpc is None:  # built once (loading the registry and casadi takes seconds)
            self._registry = default_registry()
            self._mpc = self._registry.create("planner", ComponentSpec(type="mpc_cv"), self.context)
            self._predictor = self._registry.create("predictor", ComponentSpec(type="constant_velocity"), self.context)
        self._mpc.reset(0)  # cold start: the same in a rollout and when followed
        tracker = self._registry.create("tracker", ComponentSpec(type="ground_truth"), self.context)
        tracker.reset(0)

        state: dict[str, Any] = {"plan": None, "age": 0}

        def mpc(w: Any) -> tuple[np.ndarray, float]:
            obs = w.observe()
            tracks = tracker.update(obs)
            if state["plan"] is None or state["age"] >= self.rollout.mpc_every:
                state["age"] = 0
                try:
                    plan = self._mpc.plan(obs, tracks, self._predictor.predict(tracks, obs))
                    state["plan"] = obs.frame.points_to_world(np.asarray(plan.trajectory, float))
                except ComponentFailure:
                    state["plan"] = None
                    return self._drive(w, np.zeros(2))
            else:  # between solves: follow the last solution, one step on
                state["plan"] = np.concatenate([state["plan"][1:], state["plan"][-1:]])
            state["age"] += 1
            return self._follow(w, state["plan"])
        return mpc

    def _pass(self, world: Any) -> tuple[np.ndarray, float]:
        """Route direction plus a steer toward the lateral lane with the most room ahead."""
        rp, lim = self.rollout, self.context.robot
        pos = world.robot_position
        d = self._route.direction(pos)
        n = np.array([-d[1], d[0]])
        lanes = np.linspace(-rp.pass_width, rp.pass_width, 17)
        probe = pos + 0.6 * d + lanes[:, None] * n  # (L, 2) a little ahead in each lane
        sm = world.static_map
        free = static_clearance(probe, sm.edges, sm.discs) > lim.radius + 0.08
        act = world.active & ~world.left
        rel = world.participant_positions()[act] - pos
        ahead, lat = rel @ d, rel @ n
        near = (ahead > -0.3) & (ahead < 2.5)
        reach = world.specs.radii[act][near] + lim.radius
        if np.any(near):
            room = np.min(np.abs(lat[near][None] - lanes[:, None]) - reach[None], axis=1)  # (L,)
        else:
            room = np.full(len(lanes), np.inf)
        score = np.where(free, np.minimum(room, 1.0) - 0.1 * np.abs(lanes), -np.inf)
        if not np.any(np.isfinite(score)):
            return self._drive(world, np.zeros(2))
        best = int(np.argmax(score))
        speed = self._capped_speed(pos, lim.max_speed * (0.5 if room[best] < rp.pass_room else 1.0))
        v = speed * d + 1.5 * lanes[best] * n
        v = v * min(1.0, lim.max_speed / max(float(np.linalg.norm(v)), 1e-9))
        return self._drive(world, v)

    def _free_spot(self, pos: np.ndarray, lateral: np.ndarray, world: Any) -> np.ndarray:
        """The farthest point up to ``yield_offset`` sideways that keeps static clearance."""
        r = self.context.robot.radius
        sm = world.static_map
        for f in (1.0, 0.75, 0.5, 0.25):
            p = pos + f * self.rollout.yield_offset * lateral
            if static_clearance(p[None], sm.edges, sm.discs)[0] > r + 0.08:
                return p
        return pos.copy()

    def _capped_speed(self, pos: np.ndarray, speed: float) -> float:
        lim = self.context.robot
        d = float(np.linalg.norm(pos - self._goal))
        return min(speed, math.sqrt(2.0 * lim.max_accel * max(d - 0.05, 0.0)) + 0.05)

    def _blocked(self, world: Any, direction: np.ndarray) -> bool:
        """A participant in the robot's lane within ``block_distance`` (edge to edge)."""
        act = world.active & ~world.left
        if not np.any(act):
            return False
        rel = world.participant_positions()[act] - world.robot_position
        ahead = rel @ direction
        lateral = np.abs(rel @ np.array([-direction[1], direction[0]]))
        reach = world.specs.radii[act] + self.context.robot.radius + 0.05
        return bool(np.any((ahead > 0) & (ahead - reach < self.rollout.block_distance) & (lateral < reach)))

    def _drive(self, world: Any, v_world: np.ndarray) -> tuple[np.ndarray, float]:
        """A desired world velocity as a command the base can execute (pursuit for a unicycle)."""
        dt = self.context.control_period
        traj = np.outer(np.arange(1, 9) * dt, v_world)  # 0.8 s straight ahead at v_world
        return self._follow(world, traj + world.robot_position)

    def _follow(self, world: Any, plan_world: np.ndarray) -> tuple[np.ndarray, float]:
        frame = Frame2D(world.robot_position, float(world.robot_heading))
        cmd = trajectory_to_command(frame.points_to_frame(plan_world), self.context.control_period,
                                    self.context.robot)
        return frame.vectors_to_world(np.array([cmd.vx, cmd.vy])), float(cmd.yaw_rate)

    # ------------------------------------------------------------------------- rollouts
    def _score(self, world: Any, name: str, prefix: list[Step] | None = None) -> tuple[float, float, bool]:
        """Play strategy ``name`` for ``horizon`` cycles on ``world`` (which it changes); with
        ``prefix``, its commands first and then a fresh ``name`` (the continuation of a plan).

        Returns (score [m], the robot's route distance left at the end [m], no collision); the
        steps taken are left in ``self._recorded``."""
        rp = self.rollout
        prefix = prefix or []
        control = None if prefix else self._controller(name, world)
        penalty = 0.0
        long = self._stalled() or self._back_spot is not None
        left_cycles = int((world.time_limit - world.time) / self.context.control_period + 1e-9)
        self._recorded: list[Step] = []
        for k in range(max(0, min(rp.stall_horizon if long else rp.horizon, left_cycles))):
            at = world.robot_position.copy()
            if k < len(prefix):
                v, yaw_rate = prefix[k][0], prefix[k][1]
            else:
                control = control or self._controller(name, world)
                v, yaw_rate = control(world)
            self._recorded.append((v, yaw_rate, at))
            facts = world.step(v, yaw_rate)
            clear = facts["min_clearance"]
            hit_part = bool(clear.size and float(np.min(clear)) < 0.0)
            if hit_part or facts["min_static_clearance"] < 0.0:
                moving = np.asarray(facts["executed"][:2], dtype=float)
                if hit_part:
                    toward = world.participant_positions()[int(np.argmin(clear))] - world.robot_position
                    toward_speed = float(moving @ toward) / max(float(np.linalg.norm(toward)), 1e-9)
                else:
                    toward_speed = float(np.linalg.norm(moving))
                penalty += rp.w_collision + (rp.w_fault if toward_speed > rp.fault_speed else 0.0)
                left = self._route(world.robot_position)
                return penalty + left + rp.w_others * self._others_to_go(world), left, False
            if clear.size:
                penalty += rp.w_close * float(np.min(clear) < rp.close_margin)
            if float(np.linalg.norm(world.robot_position - self._goal)) <= self._goal_tolerance:
                return penalty - 1.0, 0.0, True  # reached: better than any position short of it
        left = self._route(world.robot_position)
        return penalty + left + rp.w_others * self._others_to_go(world), left, True

    @staticmethod
    def _others_to_go(world: Any) -> float:
        """[m] summed distance of the present reactive participants to their current targets."""
        sp = world.specs
        present = np.flatnonzero(world.active & ~world.left & sp.reactive)
        pos = world.participant_positions()
        total = 0.0
        for i in present:
            goals = sp.goals[i]
            if len(goals):
                total += float(np.linalg.norm(goals[min(int(world.goal_index[i]), len(goals) - 1)] - pos[i]))
        return total

    def deliberate(self, world: Any) -> str:
        """Try every allowed strategy from the current state; returns the best one's name and
        keeps the steps of its rollout (``_plan_steps``) to be followed exactly."""
        t0 = time.perf_counter()
        self._plans: dict[str, list[Step]] = {}
        try:
            key = self._deliberate(world)
        finally:
            self.deliberation_s += time.perf_counter() - t0
        self._plan_steps, self._plan_at = self._plans.get(key), 0
        if key == "continue":
            self.continued += 1
            return self._strategy
        return key

    def _try(self, world: Any, snap: Any, key: str, name: str, out: tuple[dict, dict, dict],
             prefix: list[Step] | None = None) -> None:
        """Score one candidate into ``out`` = (scores, left, safe), keep its steps, restore."""
        scores, left, safe = out
        scores[key], left[key], safe[key] = self._score(world, name, prefix)
        self._plans[key] = self._recorded
        world.restore(snap)

    def _deliberate(self, world: Any) -> str:
        rp = self.rollout
        stalled = self._stalled()
        if self._back_spot is not None:
            names = ["cautious", "assertive", "route", "pass", "mpc_cv"]
        else:
            names = [s for s in STRATEGIES if (s not in WAITING or not stalled) and s != "back_off"]
        snap = world.snapshot()
        scores, left, safe = {}, {}, {}
        out = (scores, left, safe)
        here = self._route(world.robot_position)
        try:
            for name in (n for n in names if n not in EXPENSIVE):
                self._try(world, snap, name, name, out)
            # the plan being followed, continued: a fresh controller of the same strategy would
            # not do what the chosen rollout promised (mpc_cv restarts cold, the experts replan)
            rest = self._remaining()
            if rest and self._strategy in names:
                self._try(world, snap, "continue", self._strategy, out, rest)
            # the expensive strategies only where no cheap one is safe and gets on
            if not any(safe[n] and here - left[n] >= rp.good_progress for n in scores):
                for name in (n for n in names if n in EXPENSIVE):
                    self._try(world, snap, name, name, out)
        finally:
            world.restore(snap)
        if not stalled:  # a stalled robot takes whatever moves it; else prefer steadiness
            scores["cautious"] = scores.get("cautious", math.inf) - rp.prefer_cautious
            incumbent = "continue" if "continue" in scores else self._strategy
            if incumbent in scores:  # hysteresis: a steady strategy gives a steady command
                scores[incumbent] -= rp.switch_margin
        self.deliberations += 1
        best = min(scores, key=scores.get)
        if self._back_spot is not None:  # hold the back-off spot until a way forward shows
            # past the point of the deadlock, not merely back to it
            way = [n for n in scores if safe[n] and left[n] <= self._deadlock_left - rp.clear_progress]
            if way or self._held_s >= rp.max_hold_s:
                self._back_spot = None
                return min(way, key=scores.get) if way else best
            return self._safe_back_off(world)
        way_out = max((here - left[n] for n in scores if safe[n]), default=-math.inf)
        if stalled and (way_out < rp.min_progress or self._no_progress_s >= rp.deadlock_s):
            self._deadlocks += 1  # no way forward: make room, farther each time
            back = min(rp.max_back, rp.back_distance * self._deadlocks)
            self._back_arc = self._route.arc_to_goal(world.robot_position) + back
            self._back_spot = self._aside(self._route.behind(world.robot_position, back), world)
            self._held_s = 0.0
            self._deadlock_left = here
            self._mark_left, self._no_progress_s = math.inf, 0.0
            return self._safe_back_off(world)
        return best

    def _safe_back_off(self, world: Any) -> str:
        """``back_off`` if its rollout is collision-free, else ``stand`` (a retreat into someone, or
        into a prop, would be the robot's fault)."""
        snap = world.snapshot()
        try:
            _, _, safe = self._score(world, "back_off")
            self._plans["back_off"] = self._recorded
        finally:
            world.restore(snap)
        return "back_off" if safe else "stand"

    def _plan_route(self, world: Any) -> None:
        """The episode's goal and static shortest path (once, at the first cycle)."""
        sc = world.scenario
        self._goal = world.route.goal.copy()
        self._goal_tolerance = float(sc.episode.goal_tolerance)
        self._route = RouteCostToGo(world.static_map, world.robot_position, self._goal,
                                    self.context.robot.radius + 0.05, (0.0, 0.0, *sc.world.size))
        # route arcs [m from the goal] in a narrowing, sampled every 0.2 m
        arcs = np.arange(0.0, float(self._route.to_goal[0]) + 0.2, 0.2)
        pts = np.stack([self._route.point_at(a) for a in arcs])
        tangent = np.stack([self._route.point_at(a - 0.1) - self._route.point_at(a + 0.1) for a in arcs])
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1) / np.maximum(np.linalg.norm(tangent, axis=1), 1e-9)[:, None]
        width = passage_width(pts, normal, world.static_map)
        self._narrow_arcs = arcs[width < self.rollout.narrow_width]

    def _remaining(self) -> list[Step]:
        """The steps of the followed rollout not yet taken ([] when none is followed)."""
        return [] if self._plan_steps is None else self._plan_steps[self._plan_at:]

    def _next_step(self, world: Any) -> tuple[np.ndarray, float]:
        """The chosen rollout's next command while the world is where that rollout was (it is
        exact), else the strategy's controller (a robot pushed off its rollout, or past its end)."""
        steps = self._plan_steps
        # the loop passes the command through the planning frame and back: equal to ~1e-15 m
        on_plan = steps is not None and self._plan_at < len(steps) and \
            float(np.max(np.abs(steps[self._plan_at][2] - world.robot_position))) < REPLAY_TOLERANCE
        if on_plan:
            v, yaw_rate, _ = steps[self._plan_at]
            self._plan_at += 1
            return v, yaw_rate
        if steps is not None and self._plan_at < len(steps):
            self.replay_misses += 1  # the world left the rollout: not exact (a fault, noise)
        self._plan_steps = None
        return self._control(world)

    def _track_progress(self, world: Any, near: bool, dt: float) -> None:
        """The no-progress clock [s]: time near people since the robot last got ``progress_step``
        closer to the goal along the route (reset away from people and while backing off)."""
        left = self._route(world.robot_position)
        if not near or self._back_spot is not None or left <= self._mark_left - self.rollout.progress_step:
            self._mark_left, self._no_progress_s = left, 0.0
        else:
            self._no_progress_s += dt

    def _stalled(self) -> bool:
        """Standing, or getting nowhere, near people for ``stall_s``."""
        return max(self._stalled_s, self._no_progress_s) >= self.rollout.stall_s

    def _needs_look(self, world: Any, near: bool) -> bool:
        """Deliberate now? (see ``slow_fraction``)."""
        if self._back_spot is not None:
            return True
        if not near:
            return False
        if self._strategy != "cautious":
            return True
        rp = self.rollout
        if float(np.linalg.norm(world.robot_velocity)) < rp.slow_fraction * self.context.robot.max_speed:
            return True
        if self._time_to_contact(world) < rp.look_ttc:
            return True
        arc = self._route.arc_to_goal(world.robot_position)  # decreasing toward the goal
        ahead = (self._narrow_arcs <= arc + 0.5) & (self._narrow_arcs >= arc - rp.narrow_lookahead)
        return bool(np.any(ahead))

    def _time_to_contact(self, world: Any) -> float:
        """[s] the soonest edge-to-edge contact of a present participant with the robot if both kept
        their velocities (gap over closing speed; inf when nobody closes in)."""
        act = world.active & ~world.left
        if not np.any(act):
            return math.inf
        rel = world.participant_positions()[act] - world.robot_position  # (n, 2)
        dist = np.maximum(np.linalg.norm(rel, axis=1), 1e-9)
        closing = -np.sum(rel * (world.participant_velocities()[act] - world.robot_velocity), axis=1) / dist
        gap = np.maximum(dist - world.specs.radii[act] - self.context.robot.radius, 0.0)
        ttc = np.where(closing > 1e-6, gap / np.maximum(closing, 1e-6), np.inf)
        return float(np.min(ttc))

    def in_conflict(self, world: Any) -> bool:
        """A participant within ``conflict_range`` (edge to edge) of the robot."""
        act = world.active & ~world.left
        if not np.any(act):
            return False
        gap = (np.linalg.norm(world.participant_positions()[act] - world.robot_position, axis=1)
               - world.specs.radii[act] - self.context.robot.radius)
        return bool(np.min(gap) < self.rollout.conflict_range)

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        world = getattr(self._loop, "world", None)
        if world is None:
            return super()._plan(observation, tracks, forecast)
        dt = self.context.control_period
        if self._route is None:
            self._plan_route(world)
        speed = float(np.linalg.norm(world.robot_velocity))
        near = self.in_conflict(world)
        self._stalled_s = self._stalled_s + dt if (speed < self.rollout.stall_speed and near) else 0.0
        self._track_progress(world, near, dt)
        self._held_s = self._held_s + dt if self._back_spot is not None else 0.0
        if self._left <= 0:
            if self._needs_look(world, near):
                self._strategy = self.deliberate(world)
            else:
                self._strategy, self._plan_steps = "cautious", None
            self._control = self._controller(self._strategy, world)
            self._left = self.rollout.commit_cycles
            self.counts[self._strategy] += 1
        self._left -= 1
        v_world, yaw_rate = self._next_step(world)
        # The plan: the command held over the horizon (the data generator records the motion).
        frame = observation.frame
        v = frame.vectors_to_frame(v_world)
        traj = np.outer(np.arange(1, self.context.horizon_steps + 1) * dt, v)
        command = Command(float(v[0]), float(v[1]), yaw_rate)
        if self.context.robot.kinematics != "holonomic":  # forward speed along the heading only
            heading = np.array([math.cos(world.robot_heading), math.sin(world.robot_heading)])
            command = Command(float(v_world @ heading), 0.0, yaw_rate)
        return Plan(stamp=observation.stamp, trajectory=traj, dt=dt, command=command,
                    diagnostics={"strategy": self._strategy, "deliberations": self.deliberations})


__all__ = ["RolloutExpert", "RolloutParams", "RouteCostToGo", "STRATEGIES"]
