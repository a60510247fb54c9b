"""Safety filter ``passthrough``: the nominal command unchanged, but never a non-finite one.

Parameters (``stack.safety_filter.params``): none (an empty block; any key is reported as unknown).

A finite nominal command comes back unchanged with status ``"pass"``. A non-finite one (NaN, inf)
never reaches the actuator (SAFETY.md rule 4): the filter brakes at ``max_accel`` from the current
velocity (``jppd_core.adapters.brake_command``) with status ``"brake"`` and
``diagnostics["reason"] = "non_finite_nominal"``. It checks no barrier: use ``cbf_qp`` for that.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel, ConfigDict

from jppd_core.adapters import brake_command
from jppd_core.interfaces import ComponentContext, FilterInput, SafetyFilter
from jppd_core.types import Command, FilterResult


class PassthroughParams(BaseModel):
    """``passthrough`` has no parameters."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class PassthroughFilter(SafetyFilter):
    """Returns the nominal command; brakes on a non-finite one."""

    def __init__(self, context: ComponentContext, params: PassthroughParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = PassthroughParams.model_validate(params if params is not None else {})

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "PassthroughFilter":
        return cls(context, params)

    def _filter(self, request: FilterInput) -> FilterResult:
        nominal = request.nominal
        stamp = request.observation.stamp
        try:
            if nominal.is_finite():
                return FilterResult(stamp=stamp, command=nominal, nominal=nominal, status="pass")
            command = brake_command(request.observation.robot.velocity, self.context.robot,
                                    self.context.control_period)
        except Exception as e:  # must not raise for bad input: brake and report
            return FilterResult(stamp=stamp, command=Command.stop(), nominal=nominal, status="brake",
                                diagnostics={"reason": f"error: {type(e).__name__}: {e}"})
        return FilterResult(stamp=stamp, command=command, nominal=nominal, status="brake",
                            diagnostics={"reason": "non_finite_nominal"})
