"""Exception tree.

``UserError`` subclasses are problems the user can fix (bad scenario file, unknown component
name); the CLI prints them in a few lines and exits with code 2, without a traceback.
``ComponentFailure`` subclasses are runtime failures of a component; each has a declared fallback
in the closed loop and a counter in the metrics.
"""

from __future__ import annotations


class JppdError(Exception):
    """Base of every error raised on purpose by jppd."""


class UserError(JppdError):
    """A problem in what the user asked for; ``lines`` are printed one per line."""

    exit_code = 2

    def __init__(self, lines: list[str] | str):
        self.lines = [lines] if isinstance(lines, str) else list(lines)
        super().__init__("\n".join(self.lines))


class ConfigError(UserError):
    """A scenario or suite file is malformed: each line names file, key path, found, expected."""


class RegistryError(UserError):
    """Unknown component name, conflicting names, or a bad plugin."""


class ComponentFailure(JppdError):
    """A component failed at run time; the loop applies the declared fallback and counts it."""

    kind = "component_failure"


class TrackerFailure(ComponentFailure):
    kind = "tracker_failure"


class PredictorFailure(ComponentFailure):
    kind = "predictor_failure"


class PlannerFailure(ComponentFailure):
    kind = "planner_failure"


class SolverFailure(PlannerFailure):
    kind = "solver_failure"


class NonFiniteOutput(ComponentFailure):
    kind = "non_finite_output"


class SafetyFilterFailure(ComponentFailure):
    kind = "filter_failure"


class ClockError(TrackerFailure):
    """Non-increasing timestamps (SAFETY.md rule 6): rejected, never absorbed."""

    kind = "clock_error"
