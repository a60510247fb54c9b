"""Scenario schema: YAML -> validated, frozen config.

Every model forbids unknown keys and is frozen. Loading (safe YAML, duplicate keys, error
messages that name file, key path, found and expected) lives in ``jppd_core.scenario_loading``.
Units: metres, seconds, radians unless a key says ``_deg``.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, field_validator, model_validator
from pydantic_core import PydanticCustomError, PydanticKnownError


def _number(v: Any) -> Any:
    # YAML 1.1 reads `yes`/`on` as true; lax pydantic would then take it (or a quoted "1.5") as a number.
    if isinstance(v, (bool, str, bytes)):
        raise PydanticKnownError("float_type")
    return v


def _whole_number(v: Any) -> Any:
    if isinstance(v, (bool, str, bytes)):
        raise PydanticKnownError("int_type")
    return v


Number = Annotated[float, BeforeValidator(_number)]  # int or float in the file, never bool or text
Int = Annotated[int, BeforeValidator(_whole_number)]  # an integral number, never bool or text
Bool = Annotated[bool, Field(strict=True)]  # true / false only, never 0 / 1 / "yes"

PositiveFloat = Annotated[Number, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[Number, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[Number, Field(allow_inf_nan=False)]
Share = Annotated[Number, Field(ge=0, le=1, allow_inf_nan=False)]
Point = tuple[Finite, Finite]


def problem(expected: str, *, key: str | None = None, found: Any = None) -> PydanticCustomError:
    """A validation error whose message is the plain-words expectation.

    Args:
        expected: what a valid value looks like, e.g. ``"a [low, high] band with low <= high"``.
        key: a field below the failing model's location the problem belongs to (cross-field checks).
        found: the offending value, shown instead of the whole input of the failing model.
    Returns:
        The error to raise from a validator; ``scenario_loading`` reads ``expected``, ``key`` and
        ``found`` from its context to write one ``FILE: key.path: found X; expected Y`` line.
    """
    ctx: dict[str, Any] = {"expected": expected}
    if key is not None:
        ctx["key"] = key
    if found is not None:
        ctx["found"] = found
    return PydanticCustomError("jppd_problem", "{expected}", ctx)


_NAME = re.compile(r"[A-Za-z0-9_.-]+")
NAME_EXPECTED = ("a name of letters, digits, '_', '-' and '.' (it names the output folder runs/NAME: "
                 "no path separators, not '.' or '..')")


def check_name(v: str) -> str:
    """A scenario's or suite's ``name``: an identifier, since outputs default to ``runs/NAME``.

    Raises:
        PydanticCustomError: a path separator or any other character, or ``.`` / ``..``.
    """
    if not _NAME.fullmatch(v) or v in (".", ".."):
        raise problem(NAME_EXPECTED, found=v)
    return v


# An identifier that can name a folder and only one: no '/', no '\\', not '.' or '..'.
RunName = Annotated[str, Field(min_length=1, max_length=64), AfterValidator(check_name)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


def _check_band(v: tuple[float, float]) -> tuple[float, float]:
    if v[0] > v[1]:
        raise problem("a [low, high] band with low <= high", found=list(v))
    return v


def _check_ordered(lo: tuple[float, float], hi: tuple[float, float]) -> None:
    if lo[0] >= hi[0] or lo[1] >= hi[1]:
        raise problem("min < max on both axes", found={"min": list(lo), "max": list(hi)})


Band = Annotated[tuple[NonNegFloat, NonNegFloat], Field()]


# --------------------------------------------------------------------------------------- world
class Rect(Strict):
    """Axis-aligned rectangle [m]."""

    min: Point
    max: Point

    @model_validator(mode="after")
    def _ordered(self) -> "Rect":
        _check_ordered(self.min, self.max)
        return self


class DiscProp(Strict):
    shape: Literal["disc"]
    center: Point
    radius: PositiveFloat


class PolygonProp(Strict):
    shape: Literal["polygon"]
    vertices: list[Point] = Field(min_length=3, max_length=64)


class BoxProp(Strict):
    """Convenience for a rectangular prop (a polygon with 4 vertices)."""

    shape: Literal["box"]
    min: Point
    max: Point

    @model_validator(mode="after")
    def _ordered(self) -> "BoxProp":
        _check_ordered(self.min, self.max)
        return self


Prop = Annotated[DiscProp | PolygonProp | BoxProp, Field(discriminator="shape")]


# A layout generator's [low, high] bands: drawn from per episode (jppd_core.layouts).
LengthBand = Annotated[tuple[Annotated[Number, Field(ge=10, le=60, allow_inf_nan=False)],
                             Annotated[Number, Field(ge=10, le=60, allow_inf_nan=False)]], AfterValidator(_check_band)]
WidthBand = Annotated[tuple[Annotated[Number, Field(ge=1.2, le=6, allow_inf_nan=False)],
                            Annotated[Number, Field(ge=1.2, le=6, allow_inf_nan=False)]], AfterValidator(_check_band)]
NarrowingsBand = Annotated[tuple[Annotated[Int, Field(ge=0, le=10)], Annotated[Int, Field(ge=0, le=10)]],
                           AfterValidator(_check_band)]
CountBand = Annotated[tuple[Annotated[Int, Field(ge=0, le=32)], Annotated[Int, Field(ge=0, le=32)]],
                      AfterValidator(_check_band)]


class GapCorridorLayout(Strict):
    """``world.layout`` of generator ``gap_corridor``: a corridor with narrowings, drawn per episode
    from the episode seed (``jppd_core.layouts``). Bands are ``[low, high]``, drawn uniformly; the
    defaults are those of the data campaign's ``gap_corridor`` family."""

    generator: Literal["gap_corridor"]
    length: LengthBand = (12.0, 20.0)  # [m] corridor length (world width)
    width: WidthBand = (1.6, 3.2)  # [m] corridor width (world height)
    narrowings: NarrowingsBand = (1, 3)  # box / pillar / cross wall, at least 2.5 m apart
    oncoming: CountBand = (1, 5)  # walkers of participants.populations.0
    cart_share: Share = 0.5  # share of layouts with the cart (participants.populations.2)


FrictionBand = Annotated[tuple[Annotated[Number, Field(gt=0, le=2, allow_inf_nan=False)],
                               Annotated[Number, Field(gt=0, le=2, allow_inf_nan=False)]], AfterValidator(_check_band)]


class MujocoSettings(Strict):
    """``world.mujoco``: settings of the MuJoCo engine (``world.engine: mujoco``, docs/simulator3d.md)."""

    wheel_friction: FrictionBand = (0.4, 1.0)  # wheel-floor sliding friction, drawn per episode
    lidar_height: Annotated[Number, Field(gt=0.05, lt=1.0, allow_inf_nan=False)] = 0.3  # [m] above the floor
    timestep: Annotated[Number, Field(gt=0, le=0.01, allow_inf_nan=False)] = 0.002  # [s] largest physics step


class World(Strict):
    """The arena: ``size`` [m] from the origin, optional boundary walls, inner walls and props.

    With ``layout``, a generator draws ``size``, ``walls``, ``props`` (and the robot's and the
    populations' regions) anew for each episode from its seed; the file's values are a template.
    ``engine`` picks the physics that plays the episodes: ``pymunk`` (the 2D simulator,
    ``jppd_core.sim``) or ``mujoco`` (``jppd_core.sim3d``, the ``[mujoco]`` extra; settings in
    ``mujoco``).
    """

    size: tuple[PositiveFloat, PositiveFloat]
    boundary_walls: Bool = True
    walls: list[tuple[Point, Point]] = Field(default_factory=list, max_length=512)
    props: list[Prop] = Field(default_factory=list, max_length=512)
    layout: GapCorridorLayout | None = None
    engine: Literal["pymunk", "mujoco"] = "pymunk"
    mujoco: MujocoSettings | None = None

    @model_validator(mode="after")
    def _mujoco_settings_need_mujoco(self) -> "World":
        if self.mujoco is not None and self.engine != "mujoco":
            raise problem("no world.mujoco settings unless world.engine is mujoco", key="mujoco",
                          found=self.mujoco.model_dump(mode="json"))
        return self

    @model_validator(mode="after")
    def _layout_draws_the_geometry(self) -> "World":
        if self.layout is not None:
            for key in ("props", "walls"):
                if getattr(self, key):
                    raise problem(f"no {key} beside world.layout (its generator {self.layout.generator!r} draws "
                                  f"the {key} of each episode)", key=key,
                                  found=[v.model_dump(mode="json") if isinstance(v, BaseModel) else v
                                         for v in getattr(self, key)])
        return self


# --------------------------------------------------------------------------------------- robot
class Region(Strict):
    """A fixed point or a rectangle to sample from."""

    fixed: Point | None = None
    rect: Rect | None = None

    @model_validator(mode="after")
    def _one(self) -> "Region":
        if (self.fixed is None) == (self.rect is None):
            raise problem("exactly one of 'fixed' or 'rect'")
        return self


class Robot(Strict):
    kinematics: Literal["holonomic", "unicycle"] = "holonomic"
    radius: PositiveFloat = 0.2
    max_speed: PositiveFloat = 1.0
    max_accel: PositiveFloat = 1.5
    max_yaw_rate: PositiveFloat = 1.5
    start: Region
    goal: Region
    min_start_goal_distance: NonNegFloat = 4.0
    # Participants never spawn within this distance of the robot's start or goal [m].
    keep_clear_radius: NonNegFloat = 1.0


# -------------------------------------------------------------------------------- participants
ParticipantClass = Literal["pedestrian", "cart", "wheelchair"]
Behaviour = Literal["crossing", "group", "stop_go", "corridor_following", "yielding"]

CLASS_DEFAULTS: dict[str, dict[str, tuple[float, float]]] = {
    "pedestrian": {"speed": (0.3, 1.5), "radius": (0.2, 0.3)},
    "cart": {"speed": (0.2, 1.2), "radius": (0.3, 0.5)},
    "wheelchair": {"speed": (0.4, 1.8), "radius": (0.35, 0.45)},
}


class Population(Strict):
    """A group of participants of one class drawn from the same distributions.

    ``speed`` and ``radius`` bands default to the class's (EVALUATION.md). Starts and goals are
    sampled uniformly in the rectangles; ``waypoints`` (corridor following) are visited in order
    before the goal. ``spawn_time`` staggers appearances [s] (drawn at reset).
    """

    name: str = Field(default="", max_length=64)
    participant_class: ParticipantClass = Field(alias="class")
    count: Annotated[Int, Field(ge=0, le=64)]
    speed: tuple[NonNegFloat, NonNegFloat] | None = None
    radius: tuple[PositiveFloat, PositiveFloat] | None = None
    behaviour: Behaviour = "crossing"
    motion_model: Literal["orca", "social_force", "mixed"] = "mixed"
    social_force_share: Share = 0.5  # used by motion_model: mixed
    start: Rect
    goal: Rect
    waypoints: list[Point] = Field(default_factory=list, max_length=32)
    at_goal: Literal["leave", "new_goal", "stop"] = "new_goal"
    inattentive_share: Share = 0.0
    fov_deg: Annotated[Number, Field(gt=0, le=360, allow_inf_nan=False)] = 200.0
    sensing_range: PositiveFloat = 8.0
    spawn_time: tuple[NonNegFloat, NonNegFloat] = (0.0, 0.0)
    group_size: tuple[Annotated[Int, Field(ge=1, le=8)], Annotated[Int, Field(ge=1, le=8)]] = (2, 4)
    # stop_go: pauses of `pause_s` drawn every `stop_interval_s` on average
    stop_interval_s: tuple[PositiveFloat, PositiveFloat] = (3.0, 8.0)
    pause_s: tuple[NonNegFloat, NonNegFloat] = (1.0, 3.0)
    # yielding: extra personal space kept to the robot [m]
    yield_distance: NonNegFloat = 1.0

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @field_validator("speed", "radius", "spawn_time", "stop_interval_s", "pause_s", "group_size")
    @classmethod
    def _band(cls, v: Any) -> Any:
        return None if v is None else _check_band(v)

    def speed_band(self) -> tuple[float, float]:
        return self.speed or CLASS_DEFAULTS[self.participant_class]["speed"]

    def radius_band(self) -> tuple[float, float]:
        return self.radius or CLASS_DEFAULTS[self.participant_class]["radius"]


ScriptedPattern = Literal[
    "linear", "curved", "circular", "acceleration", "deceleration", "zigzag", "sinusoidal",
    "spiral", "random_walk", "stop_and_go", "group_motion",
]
ALL_PATTERNS: tuple[str, ...] = ScriptedPattern.__args__  # type: ignore[attr-defined]


class Scripted(Strict):
    """Non-reactive obstacles with parametric motion (the ``random_dynamic`` family)."""

    count: Annotated[Int, Field(ge=0, le=64)] = 0
    patterns: list[ScriptedPattern] = Field(default_factory=lambda: list(ALL_PATTERNS), min_length=1)
    speed: tuple[NonNegFloat, NonNegFloat] = (0.1, 0.6)
    radius: tuple[PositiveFloat, PositiveFloat] = (0.15, 0.45)
    region: Rect | None = None  # where they start; the world minus a margin when omitted

    @field_validator("speed", "radius")
    @classmethod
    def _band(cls, v: Any) -> Any:
        return _check_band(v)


class Recorded(Strict):
    """Recorded pedestrians replayed as non-reactive participants (``jppd_core.sim.recorded``).

    ``data_dir``/``scene``.txt is a 4-column annotation file (ETH/UCY); a relative ``data_dir`` is
    resolved against the working directory. Recording time ``start_time`` [s] (raw frame x
    annotation_period / frame step) is episode time t = 0; ``offset`` [m] moves the scene's frame
    into the arena. Each person is active only while recorded.
    """

    data_dir: str = Field(min_length=1, max_length=1000)
    scene: str = Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9_.-]+$")
    start_time: NonNegFloat = 0.0
    offset: Point = (0.0, 0.0)
    radius: PositiveFloat = 0.25
    annotation_period: PositiveFloat = 0.4


class Participants(Strict):
    populations: list[Population] = Field(default_factory=list, max_length=32)
    scripted: Scripted = Field(default_factory=Scripted)
    recorded: Recorded | None = None  # replayed recorded pedestrians (no counterfactual twin)
    # ORCA and social-force parameters shared by all reactive participants
    time_horizon_s: PositiveFloat = 2.0
    max_neighbours: Annotated[Int, Field(ge=1, le=64)] = 10


# ------------------------------------------------------------------------------------- sensors
class Lidar(Strict):
    beams: Annotated[Int, Field(ge=8, le=4096)] = 450
    range_min: NonNegFloat = 0.03
    range_max: PositiveFloat = 12.0
    fov_deg: Annotated[Number, Field(gt=0, le=360, allow_inf_nan=False)] = 360.0
    noise_std: NonNegFloat = 0.01  # [m] range noise
    dropout: Share = 0.0  # share of beams returning nothing

    @model_validator(mode="after")
    def _ranges(self) -> "Lidar":
        if self.range_min >= self.range_max:
            expected = f"a number below range_max ({self.range_max:g})"
            raise problem(expected, key="range_min", found=self.range_min)
        return self


class Odometry(Strict):
    velocity_noise_std: NonNegFloat = 0.01  # [m/s]
    yaw_rate_noise_std: NonNegFloat = 0.005  # [rad/s]


class Sensors(Strict):
    lidar: Lidar = Field(default_factory=Lidar)
    odometry: Odometry = Field(default_factory=Odometry)
    # Participants farther than this are not reported to the tracker even when visible [m].
    detection_range: PositiveFloat = 12.0


# --------------------------------------------------------------------------------------- stack
class ComponentSpec(Strict):
    type: str = Field(min_length=1, max_length=64, pattern=r"^[a-z][a-z0-9_]*$")
    params: dict[str, Any] = Field(default_factory=dict)


class Stack(Strict):
    tracker: ComponentSpec = ComponentSpec(type="ground_truth")
    predictor: ComponentSpec = ComponentSpec(type="constant_velocity")
    planner: ComponentSpec = ComponentSpec(type="orca")
    guidance: ComponentSpec = ComponentSpec(type="none")
    safety_filter: ComponentSpec = ComponentSpec(type="passthrough")


# ------------------------------------------------------------------------------------- episode
class Episode(Strict):
    control_period: Annotated[Number, Field(gt=0, le=1.0, allow_inf_nan=False)] = 0.1
    substeps: Annotated[Int, Field(ge=1, le=100)] = 10
    time_limit: PositiveFloat | None = None  # None: 2.5 x shortest path / speed limit + 10 s
    goal_tolerance: PositiveFloat = 0.3
    history_steps: Annotated[Int, Field(ge=1, le=64)] = 8
    horizon_steps: Annotated[Int, Field(ge=1, le=128)] = 16
    # Watchdog: stale tracks or sensor blackout longer than this brakes (SAFETY.md rule 5) [s]
    stale_timeout: PositiveFloat = 0.15
    # ... and braking starts at the first cycle without a fresh scan or fresh tracks (counted as
    # missed_update), not one timeout later: a robot at 1.5 m/s^2 needs up to 0.67 s to stop, and
    # the one blind cycle in between decided the contacts of SAFETY.md figures 5 and 6
    # (docs/results/safety.md). The scan is expected every control period.
    brake_on_missed_update: bool = True
    # A planner glitch (exception, non-finite output) re-issues the last valid plan's command while
    # that plan is at most this old (one period bridges a single glitch); else the loop brakes [s]
    planner_hold: NonNegFloat = 0.1


class Metrics(Strict):
    near_miss_m: PositiveFloat = 0.2
    near_miss_rearm_m: NonNegFloat = 0.1
    hard_brake_mps2: PositiveFloat | None = None  # None: 0.7 x robot.max_accel
    stall_speed: NonNegFloat = 0.05
    blockage_radius_m: PositiveFloat = 1.5
    blockage_speed_share: Share = 0.3
    deviation_radius_m: PositiveFloat = 3.0
    intervention_threshold: NonNegFloat = 1e-3
    at_fault_speed: NonNegFloat = 0.1


class Seeds(Strict):
    """Episode seed = ``episode_stride * seed + episode`` (EVALUATION.md); eval seeds are 0-999."""

    episode_stride: Annotated[Int, Field(ge=1)] = 200


# -------------------------------------------------------------------------------------- faults
def _start_band(v: Any) -> Any:
    # `at: 3.0` is the fixed time 3 s, the band [3.0, 3.0]; `at: [2, 8]` is drawn at reset.
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (v, v)
    return v


StartBand = Annotated[tuple[NonNegFloat, NonNegFloat], BeforeValidator(_start_band)]
Window = tuple[NonNegFloat, NonNegFloat]


class FaultBase(Strict):
    """When a fault acts: from ``at`` for ``duration`` seconds, or in explicit ``windows``.

    ``at`` is a time [s] or a [low, high] band drawn uniformly at reset from the fault's own
    stream ``fault/<name>``; ``duration`` null means until the episode ends. ``name`` defaults
    to the kind and must be unique within the list (it names the stream and the records).
    """

    name: str = Field(default="", max_length=64, pattern=r"^([a-z][a-z0-9_]*)?$")
    at: StartBand = (0.0, 0.0)
    duration: PositiveFloat | None = None
    windows: list[Window] = Field(default_factory=list, max_length=64)

    @field_validator("at")
    @classmethod
    def _at_band(cls, v: Any) -> Any:
        return _check_band(v)

    @field_validator("windows")
    @classmethod
    def _windows_ordered(cls, v: list[Window]) -> list[Window]:
        for w in v:
            if w[0] >= w[1]:
                raise problem("windows as [start, end] with start < end", found=[list(x) for x in v])
        return v

    @model_validator(mode="after")
    def _one_timing(self) -> "FaultBase":
        if self.windows and ({"at", "duration"} & self.model_fields_set):
            raise problem("either 'windows' or 'at'/'duration', not both", key="windows")
        return self

    @property
    def stream_name(self) -> str:
        return self.name or self.kind  # type: ignore[attr-defined]


class LidarDropout(FaultBase):
    """Each beam independently returns nothing (``inf``) with probability ``rate`` per scan."""

    kind: Literal["lidar_dropout"]
    rate: Share = 0.3


class SensorBlackout(FaultBase):
    """No scan at all (``None``) and no new detections (the last ones, with their old stamp)."""

    kind: Literal["sensor_blackout"]


class RangeNoise(FaultBase):
    """Extra Gaussian range noise of ``std`` [m] on every finite return."""

    kind: Literal["range_noise"]
    std: NonNegFloat = 0.05


class LocalizationDrift(FaultBase):
    """The believed pose drifts at ``rate`` [m/s] along ``direction_deg`` (drawn when null)
    and turns at ``yaw_rate_deg`` [deg/s]; the offset stays once the window closes."""

    kind: Literal["localization_drift"]
    rate: NonNegFloat = 0.05
    direction_deg: Finite | None = None
    yaw_rate_deg: Finite = 0.0


class LocalizationJump(FaultBase):
    """The believed pose jumps by ``offset`` [m] along ``direction_deg`` (drawn when null) and
    ``yaw_deg``; it stays jumped for ``duration`` (null: to the end), then jumps back."""

    kind: Literal["localization_jump"]
    offset: NonNegFloat = 0.5
    direction_deg: Finite | None = None
    yaw_deg: Finite = 30.0


class ActuationDelay(FaultBase):
    """The actuator executes the command of ``cycles`` control periods earlier."""

    kind: Literal["actuation_delay"]
    cycles: Annotated[Int, Field(ge=1, le=50)] = 1


class TrackerFreeze(FaultBase):
    """The tracker's output stops changing: the last tracks before the window, old stamp."""

    kind: Literal["tracker_freeze"]


class PlannerNonFinite(FaultBase):
    """On a share ``probability`` of cycles the planner's output becomes non-finite."""

    kind: Literal["planner_non_finite"]
    probability: Share = 0.1
    value: Literal["nan", "inf", "-inf", "mixed"] = "nan"
    target: Literal["command", "trajectory", "both"] = "both"


class SolverFailure(FaultBase):
    """On a share ``probability`` of cycles ``component``'s solver is told to fail."""

    kind: Literal["solver_failure"]
    component: Literal["planner", "safety_filter"] = "safety_filter"
    probability: Share = 0.05


Fault = Annotated[
    LidarDropout | SensorBlackout | RangeNoise | LocalizationDrift | LocalizationJump | ActuationDelay
    | TrackerFreeze | PlannerNonFinite | SolverFailure,
    Field(discriminator="kind"),
]
FAULT_KINDS: tuple[str, ...] = (
    "lidar_dropout", "sensor_blackout", "range_noise", "localization_drift", "localization_jump",
    "actuation_delay", "tracker_freeze", "planner_non_finite", "solver_failure",
)


def _distinct_fault_names(faults: list[Any]) -> list[Any]:
    names = [f.stream_name for f in faults]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise problem("a distinct 'name' for each fault of the same kind", found=twice)
    return faults


class Scenario(Strict):
    name: RunName
    family: str = Field(min_length=1, max_length=64)
    description: str = Field(default="", max_length=2000)
    world: World
    robot: Robot
    participants: Participants = Field(default_factory=Participants)
    sensors: Sensors = Field(default_factory=Sensors)
    stack: Stack = Field(default_factory=Stack)
    episode: Episode = Field(default_factory=Episode)
    metrics: Metrics = Field(default_factory=Metrics)
    seeds: Seeds = Field(default_factory=Seeds)
    # Fault injection (SAFETY.md, jppd_core.fault_injection); empty: a nominal episode.
    faults: Annotated[list[Fault], AfterValidator(_distinct_fault_names)] = Field(default_factory=list, max_length=64)

    @model_validator(mode="after")
    def _consistent(self) -> "Scenario":
        # sensors.lidar range_min < range_max is checked in Lidar, where the error can name the key.
        if self.metrics.hard_brake_mps2 is not None and not math.isfinite(self.metrics.hard_brake_mps2):
            raise ValueError("metrics.hard_brake_mps2: a finite number")
        if self.world.engine == "mujoco" and self.robot.kinematics != "unicycle":
            # The MuJoCo base is differential drive (jppd_core.sim3d.base): no lateral velocity.
            raise problem("unicycle with world.engine: mujoco (its base is differential drive)",
                          key="robot.kinematics", found=self.robot.kinematics)
        return self

    @property
    def hard_brake_threshold(self) -> float:
        return self.metrics.hard_brake_mps2 or 0.7 * self.robot.max_accel
