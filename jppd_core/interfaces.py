"""The five component kinds: tracker, predictor, planner, guidance, safety filter.

Each is a small ABC with a lifecycle (``reset``) and one compute method. The public compute
method is a template: it times the call with a monotonic clock and stores the latency in
``last_latency_s``, then calls the ``_``-prefixed method a plugin implements. Timings are observed,
never used for decisions. Dependencies come in through the constructor (``ComponentContext``).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from jppd_core.types import (
    Command,
    FilterResult,
    Forecast,
    LidarScan,
    Observation,
    Plan,
    RobotLimits,
    StaticMap,
    Tracks,
)

if TYPE_CHECKING:
    from jppd_core.faults import FaultHooks


@dataclass(frozen=True)
class ComponentContext:
    """What every factory receives besides its parameters.

    ``rng`` is the component's own seeded stream; it is re-seeded through ``reset(seed)`` at
    every episode so a component may also draw from ``np.random.default_rng(seed)`` there.

    Typed run-wide fields (set by ``jppd_core.loop.build_stack``): ``faults``, the fault hooks
    (``jppd_core.faults.FaultHooks``; a component that injects its own failures asks
    ``faults.force_failure``); ``guidance``, the scenario's guidance instance as the stack was
    built (a planner that uses guidance gets the one it must use through
    ``Planner.use_guidance``, which may be a different, planner-declared default);
    ``trust_checkpoint``, ``jppd run --trust-checkpoint``. ``extras`` carries them too, under
    the same names (``extras["faults"]``, ``extras["guidance"]``, ``extras["trust_checkpoint"]``),
    for plugins written against the older context; new code reads the fields
    (``context_value`` reads either).
    """

    control_period: float  # [s]
    horizon_steps: int  # K, future steps at the control period
    history_steps: int  # H, past steps kept in track histories
    robot: RobotLimits
    rng: np.random.Generator
    device: str = "cpu"
    extras: dict[str, Any] = field(default_factory=dict)
    faults: FaultHooks | None = None
    guidance: Guidance | None = None
    trust_checkpoint: bool = False


def context_value(context: ComponentContext, name: str, default: Any = None) -> Any:
    """``context.<name>`` (``faults``, ``guidance``, ``trust_checkpoint``) when set, else
    ``context.extras[name]`` (contexts built by older code or by hand), else ``default``."""
    value = getattr(context, name, None)
    if value is not None and value is not False:
        return value
    return context.extras.get(name, default if value is None else value)


class Component(ABC):
    """Common lifecycle and timing of every component."""

    kind: ClassVar[str] = "component"

    def __init__(self, context: ComponentContext):
        self.context = context
        self.last_latency_s: float = 0.0

    def reset(self, seed: int) -> None:
        """Start a new episode. ``seed`` is this component's episode seed (its own stream)."""

    def _timed(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            self.last_latency_s = time.perf_counter() - start


class Tracker(Component):
    """Sensor data -> tracked participants."""

    kind = "tracker"

    def update(self, observation: Observation) -> Tracks:
        """Fuse one cycle's sensor data into tracks (planning frame). Raises ``TrackerFailure``."""
        return self._timed(self._update, observation)

    @abstractmethod
    def _update(self, observation: Observation) -> Tracks: ...


class Predictor(Component):
    """Tracks -> M weighted samples of each participant's future."""

    kind = "predictor"

    def predict(self, tracks: Tracks, observation: Observation) -> Forecast:
        """Forecast K steps at the control period. Raises ``PredictorFailure``."""
        return self._timed(self._predict, tracks, observation)

    @abstractmethod
    def _predict(self, tracks: Tracks, observation: Observation) -> Forecast: ...


class Planner(Component):
    """Ego state, goal, tracks, map, optional predictions -> ego trajectory and command.

    A joint planner sets ``predicts_jointly = True``; the loop then skips the predictor stage and
    the planner may return its participant futures in ``Plan.participant_futures``.

    Guidance: a planner that evaluates a guidance potential sets ``uses_guidance = True``.
    ``jppd_core.loop.build_stack`` then hands it, once, after building it, the guidance it is to
    use (``use_guidance``): the scenario's ``stack.guidance`` when that names one, else the
    planner's own ``default_guidance()`` (built through the registry like any component), so a
    scenario saying ``guidance: {type: none}`` (or nothing) keeps the planner's declared
    behaviour. The planner evaluates it itself, inside its ``plan`` call: through the numpy
    interface (``prepare`` once per cycle, then ``value_and_grad``) or a plugin's own fast path
    that reports its time with ``Guidance.add_latency``. A planner with ``uses_guidance = False``
    (the default) is refused at build time when the scenario names a guidance other than
    ``none``.
    """

    kind = "planner"
    predicts_jointly: ClassVar[bool] = False
    uses_predictions: ClassVar[bool] = True
    uses_guidance: ClassVar[bool] = False

    def default_guidance(self) -> tuple[str, dict[str, Any]]:
        """(registered guidance name, its params) this planner uses when the scenario names none;
        ``("none", {})`` for none. Asked only when ``uses_guidance``."""
        return "none", {}

    def use_guidance(self, guidance: Guidance) -> None:
        """Called once by ``build_stack`` (``uses_guidance`` planners only), before any episode,
        with the guidance this planner must evaluate. May raise ``errors.UserError`` when it
        cannot use that guidance (say why, naming the scenario key)."""
        self.guidance = guidance

    def plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        """Plan one cycle. Raises ``PlannerFailure`` (or ``SolverFailure``)."""
        return self._timed(self._plan, observation, tracks, forecast)

    @abstractmethod
    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan: ...


@dataclass(frozen=True)
class GuidanceContext:
    """What a guidance potential is prepared with once per control cycle (planning frame)."""

    stamp: float  # [s]
    tracks: Tracks
    static_map: StaticMap
    robot_radius: float  # [m]
    dt: float  # [s] spacing of the K future steps
    scan: LidarScan | None = None
    condition: Any = None  # the planner's own condition (e.g. an encoded context)


class Guidance(Component):
    """A differentiable safety cost over joint futures.

    ``Y`` has shape (M, N + 1, K, 2) in metres in the planning frame; row 0 is the robot, rows
    1..N follow ``context.tracks`` order. Numpy at the boundary; a plugin may keep a torch fast
    path inside itself.
    """

    kind = "guidance"
    is_zero: ClassVar[bool] = False  # identically zero (``none``): a planner may skip evaluating it
    cycle_latency_s: float = 0.0  # [s] time spent in this guidance since ``begin_cycle``

    def begin_cycle(self) -> None:
        """The control cycle calls it before the planner: ``cycle_latency_s`` restarts at 0."""
        self.cycle_latency_s = 0.0

    def add_latency(self, seconds: float) -> None:
        """A planner's fast path (evaluating this guidance without ``value_and_grad``, e.g. on
        its own torch tensors) reports the time it spent in it this cycle."""
        self.cycle_latency_s += float(seconds)

    def _timed(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        try:
            return super()._timed(fn, *args, **kwargs)
        finally:
            self.cycle_latency_s += max(self.last_latency_s, 0.0)

    def prepare(self, context: GuidanceContext) -> None:
        """Called by the planner that evaluates this guidance, once per control cycle before any
        ``value_and_grad``."""
        self._timed(self._prepare, context)

    def value_and_grad(self, joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Returns (cost (M,), gradient (M, N + 1, K, 2) [1/m]) of the safety cost."""
        return self._timed(self._value_and_grad, joint)

    def _prepare(self, context: GuidanceContext) -> None:
        self.guidance_context = context

    @abstractmethod
    def _value_and_grad(self, joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class FilterInput:
    """What the safety filter sees: the nominal command and the latest perception (planning frame)."""

    observation: Observation
    tracks: Tracks
    nominal: Command
    plan: Plan | None


class SafetyFilter(Component):
    """Nominal command -> the closest command that keeps every barrier condition, or brake.

    The last stage on the command path (SAFETY.md rule 1).
    """

    kind = "safety_filter"

    def filter(self, request: FilterInput) -> FilterResult:
        """Filter one command. Must not raise for bad numbers: brake and report instead."""
        return self._timed(self._filter, request)

    @abstractmethod
    def _filter(self, request: FilterInput) -> FilterResult: ...


COMPONENT_KINDS: tuple[str, ...] = ("tracker", "predictor", "planner", "guidance", "safety_filter")
BASE_CLASSES: dict[str, type[Component]] = {
    "tracker": Tracker,
    "predictor": Predictor,
    "planner": Planner,
    "guidance": Guidance,
    "safety_filter": SafetyFilter,
}
