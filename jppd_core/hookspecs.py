"""Registration hooks: one per component kind, all in this module.

A plugin is a module (or any object) with functions marked ``@hookimpl`` whose names are the hook
names below. Each returns a list of ``ComponentInfo`` records. The registry
(``jppd_core.registry.Registry``) calls every hook once per plugin, right after the plugin is
registered (at ``Registry.load()`` for entry-point plugins, at ``Registry.register_plugin()`` for
plugins registered in code), and indexes the records by (kind, name).

Hooks register; interfaces run: the closed loop never calls a hook. It asks the registry for a
component by name and then calls the component's typed interface methods.

A minimal plugin::

    from jppd_core.hookspecs import ComponentInfo, hookimpl

    @hookimpl
    def jppd_register_planners():
        return [ComponentInfo("my_planner", "planner", MyPlanner.from_params, "What it does.", MyParams)]
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pluggy

from jppd_core.interfaces import COMPONENT_KINDS, Component, ComponentContext

PROJECT_NAME = "jppd"
hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)

NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]*$")

Factory = Callable[[dict[str, Any], ComponentContext], Component]


@dataclass(frozen=True)
class ComponentInfo:
    """One registered component: what a registration hook returns a list of.

    ``factory(params, context)`` builds the component. ``params`` is the dict of the scenario's
    ``stack.<kind>.params`` block, already validated against ``params`` (when given) and completed
    with its defaults. ``params`` is a pydantic model (``extra="forbid"`` so typos are reported)
    or a dataclass; it documents the parameters and lets the registry validate them before the
    factory runs. Every parameter should have a default, so the component can be built with
    ``params: {}`` (the conformance kit does that).
    """

    name: str  # registered name, lowercase with underscores, stable (e.g. "orca")
    kind: str  # one of interfaces.COMPONENT_KINDS; must match the hook that returned it
    factory: Factory
    description: str  # one line, shown by `jppd plugins`
    params: type | None = None  # pydantic model or dataclass of the parameters

    def problems(self) -> list[str]:
        """What is wrong with this record (empty when it is well formed)."""
        out = []
        if not isinstance(self.name, str) or not NAME_PATTERN.match(self.name):
            out.append(f"name {self.name!r} is not lowercase letters, digits and underscores")
        if self.kind not in COMPONENT_KINDS:
            out.append(f"kind {self.kind!r} is not one of {', '.join(COMPONENT_KINDS)}")
        if not callable(self.factory):
            out.append(f"factory {self.factory!r} is not callable")
        if self.params is not None and not isinstance(self.params, type):
            out.append(f"params {self.params!r} is not a class (a pydantic model or a dataclass)")
        return out


@hookspec
def jppd_register_trackers() -> list[ComponentInfo]:
    """Return the trackers this plugin provides (``kind="tracker"``).

    Called by ``Registry`` once, when the plugin is registered (``Registry.load`` or
    ``Registry.register_plugin``). Must return a list of ``ComponentInfo`` whose factories build
    ``interfaces.Tracker`` subclasses. Must not build components or touch hardware: it only
    describes them.
    """


@hookspec
def jppd_register_predictors() -> list[ComponentInfo]:
    """Return the predictors this plugin provides (``kind="predictor"``).

    Called by ``Registry`` once, when the plugin is registered. Must return a list of
    ``ComponentInfo`` whose factories build ``interfaces.Predictor`` subclasses.
    """


@hookspec
def jppd_register_planners() -> list[ComponentInfo]:
    """Return the planners this plugin provides (``kind="planner"``).

    Called by ``Registry`` once, when the plugin is registered. Must return a list of
    ``ComponentInfo`` whose factories build ``interfaces.Planner`` subclasses. A planner that uses
    guidance declares ``Planner.uses_guidance``; ``jppd_core.loop.build_stack`` then hands it the
    instance to evaluate through ``Planner.use_guidance`` (the scenario's ``stack.guidance``, or
    the planner's ``default_guidance()`` when that is ``none``), and refuses a guidance other than
    ``none`` for a planner that does not declare it. ``context.guidance`` (and, for older
    plugins, ``context.extras["guidance"]``) is the scenario's instance.
    """


@hookspec
def jppd_register_guidance() -> list[ComponentInfo]:
    """Return the guidance potentials this plugin provides (``kind="guidance"``).

    Called by ``Registry`` once, when the plugin is registered. Must return a list of
    ``ComponentInfo`` whose factories build ``interfaces.Guidance`` subclasses. The control cycle
    never evaluates a guidance: the planner it is handed to does (``prepare`` once per cycle, then
    ``value_and_grad``, or a fast path of the planner's plugin that reports its time with
    ``Guidance.add_latency``); ``is_zero = True`` marks one that is identically zero.
    """


@hookspec
def jppd_register_safety_filters() -> list[ComponentInfo]:
    """Return the safety filters this plugin provides (``kind="safety_filter"``).

    Called by ``Registry`` once, when the plugin is registered. Must return a list of
    ``ComponentInfo`` whose factories build ``interfaces.SafetyFilter`` subclasses.
    """


HOOK_FOR_KIND: dict[str, str] = {
    "tracker": "jppd_register_trackers",
    "predictor": "jppd_register_predictors",
    "planner": "jppd_register_planners",
    "guidance": "jppd_register_guidance",
    "safety_filter": "jppd_register_safety_filters",
}
KIND_FOR_HOOK: dict[str, str] = {hook: kind for kind, hook in HOOK_FOR_KIND.items()}
