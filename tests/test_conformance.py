"""Every registered component of every kind passes the conformance kit (jppd_core.testing)."""

from __future__ import annotations

import importlib.util

import pytest

from jppd_core.interfaces import COMPONENT_KINDS
from jppd_core.registry import Registry
from jppd_core.testing import check_component, make_context

REGISTRY = Registry.load()
CASES = [(kind, name) for kind in COMPONENT_KINDS for name in REGISTRY.names(kind)]
# Components that need a core module still being written are checked once it exists.
NEEDS = {("planner", "orca"): "jppd_core.sim.orca"}
# Plugins that must build with the core alone: an ImportError there fails, it is never skipped.
CORE_PLUGINS = {"builtin", "reactive"}


def _params(kind: str, name: str, tmp_path_factory: pytest.TempPathFactory) -> dict | None:
    """Params other than the defaults: ``sarl`` until its trained checkpoint (``sarl.pt``) is
    shipped runs on a small untrained one made here (its default checkpoint is refused when missing)."""
    if (kind, name) == ("planner", "sarl"):
        from jppd_sarl.checkpoint import PACKAGE_DIR
        from jppd_sarl.params import DEFAULT_CHECKPOINT

        if not (PACKAGE_DIR / "checkpoints" / DEFAULT_CHECKPOINT).is_file():
            from jppd_sarl.testing import tiny_checkpoint  # torch: a missing extra skips below

            return {"checkpoint": str(tiny_checkpoint(tmp_path_factory.getbasetemp() / "sarl_tiny.pt"))}
    return None


def test_builtin_plugin_loaded() -> None:
    assert "builtin" in REGISTRY.loaded, REGISTRY.failed
    assert "builtin" not in REGISTRY.failed


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
@pytest.mark.parametrize(("kind", "name"), CASES, ids=[f"{k}:{n}" for k, n in CASES])
def test_component_conforms(kind: str, name: str, kinematics: str, tmp_path_factory: pytest.TempPathFactory) -> None:
    module = NEEDS.get((kind, name))
    if module is not None and importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} does not exist yet")
    try:
        check_component(kind, REGISTRY.info(kind, name), make_context(kinematics),
                        params=_params(kind, name, tmp_path_factory))
    except ImportError as exc:  # the component's extra is not installed (a core-only environment)
        provider = REGISTRY.providers(kind)[name]
        why = REGISTRY.extra_needed(provider, exc)
        if why is None or provider in CORE_PLUGINS:
            raise
        pytest.skip(f"{kind} {name!r} (plugin {provider!r}) {why}")


# ------------------------------------------------------------- the kit catches what it should
import numpy as np  # noqa: E402

from jppd_builtin.ground_truth import GroundTruthTracker  # noqa: E402
from jppd_builtin.no_guidance import NoGuidance  # noqa: E402
from jppd_builtin.passthrough import PassthroughFilter  # noqa: E402
from jppd_builtin.straight import StraightPlanner  # noqa: E402
from jppd_core.hookspecs import ComponentInfo  # noqa: E402
from jppd_core.testing import ConformanceError  # noqa: E402
from jppd_core.types import FilterResult, Tracks  # noqa: E402


class FrameBugTracker(GroundTruthTracker):
    """Keeps each history sample in the planning frame of the cycle it was seen in (the classic bug)."""

    def _update(self, observation):  # type: ignore[no-untyped-def]
        tracks = super()._update(observation)
        seen = self.__dict__.setdefault("_seen", {})
        history = np.array(tracks.history)
        for row, pid in enumerate(tracks.ids.tolist()):
            seen.setdefault(pid, []).append(tracks.positions[row])
            past = seen[pid][-history.shape[1]:]
            history[row, -len(past):] = past
        return Tracks(tracks.stamp, tracks.ids, tracks.positions, tracks.velocities, tracks.radii,
                      tracks.covariances, history, tracks.history_valid, tracks.history_dt, tracks.classes)

    def reset(self, seed):  # type: ignore[no-untyped-def]
        super().reset(seed)
        self.__dict__.pop("_seen", None)


class ClockBlindTracker(GroundTruthTracker):
    def _check_clock(self, observation):  # type: ignore[no-untyped-def]
        return None


class NoisyPlanner(StraightPlanner):
    """Draws from the shared context rng without re-seeding it in reset."""

    def _plan(self, observation, tracks, forecast):  # type: ignore[no-untyped-def]
        plan = super()._plan(observation, tracks, forecast)
        jitter = self.context.rng.normal(0.0, 0.01, plan.trajectory.shape)
        return type(plan)(plan.stamp, plan.trajectory + jitter, plan.dt, plan.command)


class UntimedPlanner(StraightPlanner):
    def plan(self, observation, tracks, forecast):  # type: ignore[no-untyped-def]
        return self._plan(observation, tracks, forecast)


class WrongGradientGuidance(NoGuidance):
    def _value_and_grad(self, joint):  # type: ignore[no-untyped-def]
        y = np.asarray(joint)
        return np.sum(y**2, axis=(1, 2, 3)), 1.0 * y  # true gradient is 2 y


class LeakyFilter(PassthroughFilter):
    def _filter(self, request):  # type: ignore[no-untyped-def]
        return FilterResult(request.observation.stamp, request.nominal, request.nominal, "pass")


@pytest.mark.parametrize(
    ("kind", "cls", "message"),
    [
        ("tracker", FrameBugTracker, "re-expressed in the current planning frame"),
        ("tracker", ClockBlindTracker, "errors.ClockError"),
        ("planner", NoisyPlanner, "not deterministic"),
        ("planner", UntimedPlanner, "timing template"),
        ("guidance", WrongGradientGuidance, "finite differences"),
        ("safety_filter", LeakyFilter, "not finite"),
        ("planner", GroundTruthTracker, "not a Planner"),
    ],
)
def test_the_kit_catches_broken_components(kind: str, cls: type, message: str) -> None:
    info = ComponentInfo("broken", kind, lambda params, context: cls(context, params), "broken on purpose")
    with pytest.raises(ConformanceError, match=message):
        check_component(kind, info, make_context("unicycle"))
