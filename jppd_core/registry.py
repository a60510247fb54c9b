"""The component registry: a typed facade over ``pluggy.PluginManager``.

Plugins are found through entry points of the group ``jppd`` (``[project.entry-points.jppd]`` in a
``pyproject.toml``). The built-in components are a plugin like any other: the entry point
``builtin = "jppd_builtin.plugin"`` of the ``jppd`` distribution. The core never imports a plugin
module itself; it only loads entry points.

Loading policy (SAFETY.md rule 8):

- the built-in plugin always loads;
- a third-party entry point loads only when allowed: ``allow=None`` allows all, otherwise only the
  names listed; ``block`` always wins over ``allow``;
- the environment adds to both: ``JPPD_PLUGINS_BLOCK`` (comma separated) extends the block list,
  ``JPPD_PLUGINS_ALLOW`` (comma separated; set but empty means "no third-party plugin") is an
  allow list of its own, so with both an argument and the variable a plugin must be in both;
- a plugin that fails to import, or whose registration hook raises or returns malformed records,
  is recorded in ``Registry.failed`` and reported by a warning line naming it and the exception;
  the others still load;
- a plugin that cannot import a dependency its distribution declares in an extra (``torch`` of
  ``jppd[joint]``) is not broken but not installed in full: it goes to ``Registry.skipped`` with
  one line naming the extra (``needs the [joint] extra: pip install 'jppd[joint]'``), logged at
  INFO, and that line is what the user sees when asking for one of its components. A component
  whose factory meets such a missing module (the jppd plugins import torch, casadi, osqp and
  filterpy only when a component is built) raises ``RegistryError`` with the same line;
- a misspelled hook implementation (``pm.check_pending``), two providers of one name within a
  kind, or two plugins with one name raise ``RegistryError`` naming what clashes.

There is no global registry: ``Registry.load()`` (or ``default_registry()``) builds a fresh one.
"""

from __future__ import annotations

import difflib
import importlib.util
import logging
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from importlib import import_module, metadata
from typing import Any

import pluggy
from pydantic import BaseModel, ValidationError

from jppd_core import hookspecs
from jppd_core.config import ComponentSpec
from jppd_core.errors import JppdError, RegistryError
from jppd_core.hookspecs import HOOK_FOR_KIND, KIND_FOR_HOOK, ComponentInfo
from jppd_core.interfaces import BASE_CLASSES, COMPONENT_KINDS, Component, ComponentContext

ENTRY_POINT_GROUP = "jppd"
DISTRIBUTION = "jppd"
BUILTIN_PLUGIN = "builtin"
BUILTIN_MODULE = "jppd_builtin.plugin"
ENV_ALLOW = "JPPD_PLUGINS_ALLOW"
ENV_BLOCK = "JPPD_PLUGINS_BLOCK"

log = logging.getLogger("jppd.registry")


@dataclass(frozen=True)
class RegisteredComponent:
    """One (kind, name) in the registry and the plugin that provides it."""

    kind: str
    name: str
    provider: str  # plugin name (the entry point name, or the name given to register_plugin)
    info: ComponentInfo


def _discover_entry_points() -> list[Any]:
    """Entry points of the group ``jppd``, sorted by name (a seam for tests to monkeypatch)."""
    return sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: (ep.name, ep.value))


def _module_of(ep: Any) -> str:
    return str(ep.value).split(":")[0].strip()


def _dist_of(ep: Any) -> Any:
    return getattr(ep, "dist", None)


def _canonical(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def _is_builtin(ep: Any) -> bool:
    dist = _dist_of(ep)
    return (
        ep.name == BUILTIN_PLUGIN
        and _module_of(ep) == BUILTIN_MODULE
        and (dist is None or _canonical(dist.metadata["Name"] or "") == DISTRIBUTION)
    )


def _origin(ep: Any) -> str:
    dist = _dist_of(ep)
    if dist is None:
        return f"entry point {ep.name} = {ep.value}"
    return f"entry point {ep.name} = {ep.value} (distribution {dist.metadata['Name']} {dist.version})"


def _names(value: str | Iterable[str] | None) -> list[str] | None:
    if value is None:
        return None
    items = value.split(",") if isinstance(value, str) else list(value)
    return [s.strip() for s in items if s.strip()]


def _suggest(word: str, options: Iterable[str], n: int = 3) -> str:
    close = difflib.get_close_matches(word, list(options), n=n, cutoff=0.6)
    return f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


_REQ_NAME = re.compile(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)")
_EXTRA_MARKER = re.compile(r"extra\s*==\s*[\"']([^\"']+)[\"']")


def _top_module(exc: BaseException) -> str | None:
    name = getattr(exc, "name", None)
    return name.split(".")[0] if isinstance(name, str) and name else None


def missing_extra(exc: BaseException, dist: Any, prefer: str | None = None) -> str | None:
    """The line telling which extra of ``dist`` provides the module ``exc`` (an ImportError) misses.

    ``dist`` is the plugin's ``importlib.metadata.Distribution`` (None: unknown). The missing
    module's top-level name is matched against the requirements of each extra of ``dist``
    (``torch>=2.10; extra == "joint"``); ``prefer`` (the plugin's name) picks among several extras
    that provide it, else the first by name, ``all`` last. Returns None when no extra provides it:
    then the import error is a bug, not a missing install, and is reported as such.
    """
    module = _top_module(exc) if isinstance(exc, ImportError) else None
    if module is None or dist is None or importlib.util.find_spec(module) is not None:
        return None  # no module name, no declared extras, or the module is there and broke inside
    try:
        requires = dist.requires or []
        dist_name = dist.metadata["Name"] or DISTRIBUTION
    except Exception:
        return None
    extras: set[str] = set()
    for line in requires:
        req, _, marker = line.partition(";")
        name = _REQ_NAME.match(req)
        if name is not None and _canonical(name.group(1)) == _canonical(module):
            extras.update(_EXTRA_MARKER.findall(marker))
    if not extras:
        return None
    pick = prefer if prefer in extras else sorted(extras, key=lambda e: (e == "all", e))[0]
    return (f"needs the [{pick}] extra, which is not installed (No module named {module!r}): "
            f"pip install '{dist_name}[{pick}]'")


class _PluginBroken(Exception):
    """A plugin's registration hook raised or returned malformed records."""


class Registry:
    """Components by (kind, name), gathered from plugins through the registration hooks."""

    def __init__(self) -> None:
        self._pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
        self._pm.add_hookspecs(hookspecs)
        self._index: dict[str, dict[str, RegisteredComponent]] = {k: {} for k in COMPONENT_KINDS}
        self.loaded: dict[str, str] = {}  # plugin name -> where it came from
        self.failed: dict[str, str] = {}  # plugin name -> why it did not load
        self.skipped: dict[str, str] = {}  # plugin name -> why it was not loaded (allow/block)
        self.warnings: list[str] = []  # every warning line reported while loading
        self.first_party: set[str] = set()  # plugins shipped in the jppd distribution itself
        self._dists: dict[str, Any] = {}  # plugin name -> its distribution (for the extras it declares)

    # ------------------------------------------------------------------------------- loading
    @classmethod
    def load(
        cls,
        allow: Sequence[str] | None = None,
        block: Sequence[str] = (),
        entry_points: bool = True,
    ) -> "Registry":
        """Build a registry from the installed entry points of group ``jppd``.

        Args:
            allow: third-party plugin (entry point) names that may load; None allows all.
            block: plugin names that never load; wins over ``allow``.
            entry_points: False loads the built-in plugin only (no third-party entry point).
        Returns:
            a fresh ``Registry``; see ``failed`` and ``skipped`` for what did not load.
        Raises:
            RegistryError: a misspelled hook implementation, two providers of one component name,
                or two plugins of one name.
        """
        reg = cls()
        allow_list = _names(allow)
        env_allow = _names(os.environ.get(ENV_ALLOW))
        if allow_list is not None and env_allow is not None:
            allowed: set[str] | None = set(allow_list) & set(env_allow)
        elif allow_list is not None or env_allow is not None:
            allowed = set(allow_list if allow_list is not None else env_allow or [])
        else:
            allowed = None
        blocked = set(_names(block) or []) | set(_names(os.environ.get(ENV_BLOCK)) or [])
        if BUILTIN_PLUGIN in blocked:
            reg._warn(f"jppd: the built-in plugin {BUILTIN_PLUGIN!r} cannot be blocked; it is loaded")

        found = _discover_entry_points()
        builtin = [ep for ep in found if _is_builtin(ep)]
        if builtin:
            reg._load_entry_point(builtin[0])
        else:
            # Running from a source tree that was never installed: no entry points exist.
            reg._load_module(
                BUILTIN_PLUGIN,
                BUILTIN_MODULE,
                origin=f"module {BUILTIN_MODULE} (the jppd entry points were not found)",
                hint="install the project with `pip install -e .`",
            )
        if entry_points:
            names = set()
            for ep in found:
                if _is_builtin(ep):
                    continue
                names.add(ep.name)
                if ep.name in blocked:
                    reg.skipped[ep.name] = "blocked (block list or JPPD_PLUGINS_BLOCK)"
                elif allowed is not None and ep.name not in allowed:
                    reg.skipped[ep.name] = "not in the allow list (allow or JPPD_PLUGINS_ALLOW)"
                else:
                    reg._load_entry_point(ep)
            for name in sorted((allowed or set()) - names - {BUILTIN_PLUGIN}):
                reg._warn(f"jppd: allowed plugin {name!r} is not installed (no entry point in group 'jppd')")
        reg._check_pending(None)
        return reg

    def register_plugin(self, obj: object, name: str, origin: str = "registered in code") -> None:
        """Register a plugin object (a module, class or instance with ``@hookimpl`` functions).

        Used by tests and by code that swaps a component in (register, then name it in the
        stack). Raises ``RegistryError`` on a misspelled hook, a name clash, or malformed records.
        """
        if not isinstance(name, str) or not name:
            raise RegistryError(f"plugin name must be a non-empty string, got {name!r}")
        if self._pm.has_plugin(name):
            raise RegistryError(
                f"two plugins are named {name!r}: {self.loaded.get(name, 'already registered')} "
                f"and {origin}; rename one entry point or block one (JPPD_PLUGINS_BLOCK)"
            )
        if self._pm.is_registered(obj):
            raise RegistryError(f"plugin {name!r}: {obj!r} is already registered as {self._pm.get_name(obj)!r}")
        try:
            self._pm.register(obj, name=name)
        except pluggy.PluginValidationError as e:
            raise RegistryError(f"plugin {name!r} ({origin}): {e}") from e
        try:
            self._check_pending(obj)
            self._warn_unmarked(obj, name)
            records = self._collect(obj, name)
            self._index_records(records, name, origin)
        except _PluginBroken as e:
            self._pm.unregister(obj)
            self._fail(name, str(e))
            return
        except BaseException:
            self._pm.unregister(obj)
            raise
        self.loaded[name] = origin

    def unregister_plugin(self, name: str) -> None:
        """Remove a plugin and every component it provided."""
        if not self._pm.has_plugin(name):
            raise RegistryError(f"no plugin named {name!r}; registered: {', '.join(self.loaded) or '(none)'}")
        self._pm.unregister(name=name)
        for kind in COMPONENT_KINDS:
            self._index[kind] = {n: e for n, e in self._index[kind].items() if e.provider != name}
        self.loaded.pop(name, None)

    def _load_entry_point(self, ep: Any) -> None:
        dist = _dist_of(ep)
        try:
            obj = ep.load()
        except (Exception, SystemExit) as e:  # a broken plugin must not take the program down
            extra = missing_extra(e, dist, prefer=ep.name)
            if extra is not None:  # not broken: installed without its extra
                self.skipped[ep.name] = extra
                log.info("jppd: plugin %r is not loaded: it %s", ep.name, extra)
                return
            self._fail(ep.name, f"importing {ep.value} raised {type(e).__name__}: {e}")
            return
        self._dists[ep.name] = dist
        self.register_plugin(obj, ep.name, origin=_origin(ep))
        if ep.name in self.loaded and dist is not None and _canonical(dist.metadata["Name"] or "") == DISTRIBUTION:
            self.first_party.add(ep.name)

    def _load_module(self, name: str, module: str, origin: str, hint: str) -> None:
        try:
            obj = import_module(module)
        except (Exception, SystemExit) as e:
            self._fail(name, f"importing {module} raised {type(e).__name__}: {e}; {hint}")
            return
        self.register_plugin(obj, name, origin=origin)
        if name in self.loaded and module == BUILTIN_MODULE:
            self.first_party.add(name)

    def extra_needed(self, plugin: str, exc: BaseException) -> str | None:
        """``missing_extra`` for a loaded plugin: the line naming the extra of its distribution that
        provides the module ``exc`` misses, or None (not a missing extra)."""
        return missing_extra(exc, self._dists.get(plugin), prefer=plugin)

    def third_party(self) -> dict[str, dict[str, Any]]:
        """Every loaded plugin not shipped in the jppd distribution (SAFETY.md rule 8).

        Returns:
            plugin name -> ``{"origin": where it came from (entry point and distribution, or
            "registered in code"), "components": ["kind:name", ...]}``, sorted by name.
        """
        out: dict[str, dict[str, Any]] = {}
        for name in sorted(set(self.loaded) - self.first_party):
            comps = sorted(f"{e.kind}:{e.name}" for k in COMPONENT_KINDS for e in self._index[k].values()
                           if e.provider == name)
            out[name] = {"origin": self.loaded[name], "components": comps}
        return out

    def plugin_record(self) -> dict[str, Any]:
        """What a run's record says about its plugins: ``third_party`` (as ``third_party()``),
        ``first_party`` (names), ``failed`` and ``skipped`` (name -> why)."""
        return {"third_party": self.third_party(), "first_party": sorted(self.first_party & set(self.loaded)),
                "failed": dict(sorted(self.failed.items())), "skipped": dict(sorted(self.skipped.items()))}

    def _check_pending(self, obj: object | None) -> None:
        try:
            self._pm.check_pending()
        except pluggy.PluginValidationError as e:
            culprit = obj if obj is not None else e.plugin
            name = self._pm.get_name(culprit) or repr(culprit)
            unknown = [
                hook
                for hook, caller in vars(self._pm.hook).items()
                if not hook.startswith("_")
                and not caller.has_spec()
                and any(impl.plugin is culprit for impl in caller.get_hookimpls())
            ]
            lines = [f"plugin {name!r} implements unknown hook(s): {', '.join(unknown)}."]
            for hook in unknown:
                hint = _suggest(hook, HOOK_FOR_KIND.values(), n=1)
                if hint:
                    lines.append(f"{hook}:{hint}")
            lines.append(f"Known hooks: {', '.join(HOOK_FOR_KIND.values())} (jppd_core.hookspecs).")
            raise RegistryError(lines) from e

    def _warn_unmarked(self, obj: object, name: str) -> None:
        for attr in dir(obj):
            if attr.startswith("jppd_register") and callable(getattr(obj, attr, None)):
                if self._pm.parse_hookimpl_opts(obj, attr) is None:
                    self._warn(f"jppd: plugin {name!r}: {attr} is not marked @hookimpl and is ignored")

    def _collect(self, obj: object, name: str) -> list[ComponentInfo]:
        records: list[ComponentInfo] = []
        for hook, kind in KIND_FOR_HOOK.items():
            caller = getattr(self._pm.hook, hook)
            for impl in caller.get_hookimpls():
                if impl.plugin is not obj:
                    continue
                if impl.hookwrapper or impl.wrapper:
                    raise _PluginBroken(f"{hook} must be a plain hook implementation, not a wrapper")
                try:
                    result = impl.function()
                except Exception as e:
                    raise _PluginBroken(f"{hook}() raised {type(e).__name__}: {e}") from e
                if not isinstance(result, (list, tuple)):
                    raise _PluginBroken(f"{hook}() returned {type(result).__name__}, expected a list of ComponentInfo")
                for info in result:
                    if not isinstance(info, ComponentInfo):
                        raise _PluginBroken(f"{hook}() returned {_short(info)}, expected ComponentInfo records")
                    problems = info.problems()
                    if info.kind != kind and info.kind in COMPONENT_KINDS:
                        problems.append(f"kind {info.kind!r} returned by {hook} (expected {kind!r})")
                    if problems:
                        raise _PluginBroken(f"{hook}(): component {info.name!r}: {'; '.join(problems)}")
                    records.append(info)
        return records

    def _index_records(self, records: list[ComponentInfo], provider: str, origin: str) -> None:
        new: dict[tuple[str, str], RegisteredComponent] = {}
        for info in records:
            key = (info.kind, info.name)
            clash = self._index[info.kind].get(info.name)
            if key in new:
                raise RegistryError(f"plugin {provider!r} registers {info.kind} {info.name!r} twice")
            if clash is not None:
                raise RegistryError(
                    [
                        f"{info.kind} {info.name!r} is provided by two plugins: {clash.provider!r} "
                        f"({self.loaded.get(clash.provider, '?')}) and {provider!r} ({origin}).",
                        "Rename one of them, or block one plugin (Registry.load(block=[...]) or "
                        "JPPD_PLUGINS_BLOCK).",
                    ]
                )
            new[key] = RegisteredComponent(info.kind, info.name, provider, info)
        for (kind, name), entry in new.items():
            self._index[kind][name] = entry

    def _fail(self, name: str, why: str) -> None:
        self.failed[name] = why
        self._warn(f"jppd: plugin {name!r} failed to load and is skipped: {why}")

    def _warn(self, line: str) -> None:
        self.warnings.append(line)
        log.warning(line)

    # ------------------------------------------------------------------------------- queries
    @property
    def plugin_manager(self) -> pluggy.PluginManager:
        """The underlying pluggy manager (for inspection; the loop never calls hooks)."""
        return self._pm

    def _kind(self, kind: str) -> dict[str, RegisteredComponent]:
        if kind not in self._index:
            raise RegistryError(f"unknown component kind {kind!r}.{_suggest(kind, COMPONENT_KINDS)} "
                                f"Kinds: {', '.join(COMPONENT_KINDS)}")
        return self._index[kind]

    def names(self, kind: str) -> list[str]:
        """Registered names of one kind, sorted."""
        return sorted(self._kind(kind))

    def providers(self, kind: str) -> dict[str, str]:
        """{component name: plugin name} for one kind."""
        return {n: e.provider for n, e in sorted(self._kind(kind).items())}

    def entries(self, kind: str | None = None) -> list[RegisteredComponent]:
        """Every registered component (of one kind, or of all kinds in kind order)."""
        kinds = COMPONENT_KINDS if kind is None else (kind,)
        return [e for k in kinds for _, e in sorted(self._kind(k).items())]

    def info(self, kind: str, name: str, key_path: str | None = None) -> ComponentInfo:
        """The record of (kind, name). Raises ``RegistryError`` with a "did you mean"."""
        entries = self._kind(kind)
        if name in entries:
            return entries[name].info
        where = key_path or f"stack.{kind}"
        lines = [f"{where}.type: unknown {kind} {name!r}.{_suggest(name, entries)}"]
        elsewhere = [k for k in COMPONENT_KINDS if k != kind and name in self._index[k]]
        if elsewhere:
            lines.append(f"{name!r} is a registered {' and '.join(elsewhere)}, not a {kind}.")
        lines.append(f"Registered {kind} names: {', '.join(sorted(entries)) or '(none)'}.")
        for plugin, why in sorted(self.failed.items()):
            lines.append(f"Plugin {plugin!r} failed to load: {why}")
        for plugin, why in sorted(self.skipped.items()):
            lines.append(f"Plugin {plugin!r} was not loaded: {'it ' + why if why.startswith('needs ') else why}")
        lines.append("`jppd plugins` lists every registered component.")
        raise RegistryError(lines)

    # ------------------------------------------------------------------------------ building
    def validate_params(
        self, kind: str, name: str, params: Mapping[str, Any], key_path: str | None = None
    ) -> dict[str, Any]:
        """Check ``params`` against the component's params model; returns them with defaults.

        Errors name the key path ``stack.<kind>.params.<key>``, what was found and what exists.
        """
        info = self.info(kind, name, key_path)
        where = f"{key_path or f'stack.{kind}'}.params"
        model = info.params
        if model is None:
            return dict(params)
        if isinstance(model, type) and issubclass(model, BaseModel):
            try:
                return model.model_validate(dict(params)).model_dump()
            except ValidationError as e:
                known = list(model.model_fields)
                raise RegistryError(_pydantic_lines(e, where, kind, name, known)) from e
        if is_dataclass(model):
            known = [f.name for f in fields(model)]
            unknown = [k for k in params if k not in known]
            if unknown:
                raise RegistryError(
                    [_unknown_key_line(where, k, kind, name, known) for k in unknown]
                )
            try:
                obj = model(**params)
            except (TypeError, ValueError) as e:
                raise RegistryError(f"{where}: {e}") from e
            return {k: getattr(obj, k) for k in known}
        raise RegistryError(f"{kind} {name!r}: params {model!r} is neither a pydantic model nor a dataclass")

    def create(
        self,
        kind: str,
        spec: ComponentSpec | str,
        context: ComponentContext,
        key_path: str | None = None,
    ) -> Component:
        """Build the component that ``spec`` names.

        Args:
            kind: one of ``interfaces.COMPONENT_KINDS``.
            spec: the scenario's ``stack.<kind>`` block (or just a registered name).
            context: what every factory receives (control period, limits, rng, extras).
            key_path: where the spec sits, for messages (default ``stack.<kind>``).
        Returns:
            an instance of ``interfaces.BASE_CLASSES[kind]``.
        Raises:
            RegistryError: unknown name, invalid params, a factory that failed or returned the
                wrong type.
        """
        if isinstance(spec, str):
            spec = ComponentSpec(type=spec)
        where = key_path or f"stack.{kind}"
        info = self.info(kind, spec.type, where)
        provider = self._index[kind][spec.type].provider
        params = self.validate_params(kind, spec.type, spec.params, where)
        try:
            obj = info.factory(params, context)
        except JppdError:
            raise
        except ImportError as e:
            extra = self.extra_needed(provider, e)
            if extra is None:
                raise RegistryError(f"{where}: building {kind} {spec.type!r} (plugin {provider!r}) raised "
                                    f"{type(e).__name__}: {e}") from e
            raise RegistryError(f"{where}: {kind} {spec.type!r} (plugin {provider!r}) {extra}") from e
        except Exception as e:
            raise RegistryError(
                f"{where}: building {kind} {spec.type!r} (plugin {provider!r}) raised "
                f"{type(e).__name__}: {e}"
            ) from e
        base = BASE_CLASSES[kind]
        if not isinstance(obj, base):
            raise RegistryError(
                f"{where}: the factory of {kind} {spec.type!r} (plugin {provider!r}) returned "
                f"{type(obj).__name__}, which is not a {base.__module__}.{base.__name__}"
            )
        return obj

    def __repr__(self) -> str:
        counts = ", ".join(f"{k}={len(v)}" for k, v in self._index.items())
        return f"Registry(plugins={sorted(self.loaded)}, {counts}, failed={sorted(self.failed)})"


def _unknown_key_line(where: str, key: str, kind: str, name: str, known: list[str]) -> str:
    return (
        f"{where}.{key}: unknown parameter of {kind} {name!r}.{_suggest(key, known)} "
        f"Expected one of: {', '.join(known) or '(no parameters)'}."
    )


def _pydantic_lines(e: ValidationError, where: str, kind: str, name: str, known: list[str]) -> list[str]:
    lines = []
    for err in e.errors():
        loc = ".".join(str(p) for p in err["loc"])
        path = f"{where}.{loc}" if loc else where
        if err["type"] == "extra_forbidden" and len(err["loc"]) == 1:
            lines.append(_unknown_key_line(where, str(err["loc"][0]), kind, name, known))
        elif err["type"] == "missing":
            lines.append(f"{path}: required parameter of {kind} {name!r} is missing.")
        else:
            lines.append(f"{path}: {err['msg']}; found {_short(err.get('input'))}.")
    return lines


def default_registry() -> Registry:
    """A fresh registry of everything installed and allowed (``Registry.load()``)."""
    return Registry.load()


__all__ = [
    "BUILTIN_PLUGIN",
    "ENTRY_POINT_GROUP",
    "ENV_ALLOW",
    "ENV_BLOCK",
    "RegisteredComponent",
    "Registry",
    "default_registry",
    "missing_extra",
]
