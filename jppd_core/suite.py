"""Benchmark suite files: schema, loading and expansion into families.

A suite file names scenario families (scenario files with optional ``--set``-style overrides and an
optional sweep of one key), the seeds and episodes of its default protocol, and optionally a
default method list and the reference method of the paired comparisons::

    name: aggregate
    seeds: [0]            # suite seeds s; episode seed = 200 s + e
    episodes: 50          # episodes e = 0 .. E-1 per family and seed
    methods: [straight, orca]
    reference: orca
    families:
      - scenario: ../random_dynamic.yaml      # relative to the suite file
        name: random_dynamic                  # label (default: the scenario's family)
        overrides: [episode.time_limit=60]
        sweep: {key: participants.scripted.count, values: [2, 4, 8, 12, 16]}
        group: aggregate                      # optional: also summarised pooled with its group

A sweep expands into one family per value, labelled ``NAME/KEY_LEAF=VALUE`` (e.g.
``random_dynamic/count=8``). Problems become ``ConfigError`` lines ``FILE: key.path: found X
(line N); expected Y``, like scenario files.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Sequence

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from jppd_core.config import Int, RunName, Scenario, problem
from jppd_core.errors import ConfigError
from jppd_core.scenario_loading import (
    _origin,
    _parse_yaml,
    _path_text,
    _Problem,
    _read_text,
    _short,
    _summarise,
    load_scenario,
)

# Named protocols (EVALUATION.md "Suite sizes"): seeds x episodes per family.
PROTOCOLS: dict[str, tuple[tuple[int, ...], int]] = {
    "quick": ((0,), 50),
    "full": ((0, 1, 2, 3, 4), 200),
}

_METHOD = re.compile(r"^[a-z0-9_]+(\+[a-z0-9_]+)?$")
_LABEL = re.compile(r"^[A-Za-z0-9_\-./=]+$")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SweepSpec(_Strict):
    """One scenario key swept over values; each value becomes its own family."""

    key: str = Field(min_length=1, max_length=200)
    values: list[Annotated[Any, Field()]] = Field(min_length=1, max_length=64)

    @field_validator("values")
    @classmethod
    def _scalars(cls, v: list[Any]) -> list[Any]:
        for x in v:
            if isinstance(x, (dict, list)) or x is None:
                raise problem("a list of plain values (numbers or strings)", found=x)
        return v


class FamilySpec(_Strict):
    """A scenario file (relative to the suite file) with overrides and an optional sweep."""

    scenario: str = Field(min_length=1, max_length=500)
    name: str | None = Field(default=None, min_length=1, max_length=64)
    overrides: list[str] = Field(default_factory=list, max_length=64)
    sweep: SweepSpec | None = None
    group: str | None = Field(default=None, min_length=1, max_length=64)  # pooled in the summary

    @field_validator("name")
    @classmethod
    def _label(cls, v: str | None) -> str | None:
        if v is not None and not _LABEL.match(v):
            raise problem("a label of letters, digits and _-./=", found=v)
        return v


class SuiteSpec(_Strict):
    """The top level of a suite file."""

    name: RunName
    description: str = Field(default="", max_length=2000)
    seeds: list[Annotated[Int, Field(ge=0)]] = Field(default_factory=lambda: [0], min_length=1, max_length=100)
    episodes: Annotated[Int, Field(ge=1)] = 50
    methods: list[str] = Field(default_factory=list, max_length=64)
    reference: str | None = None
    families: list[FamilySpec] = Field(min_length=1, max_length=64)

    @field_validator("methods")
    @classmethod
    def _methods(cls, v: list[str]) -> list[str]:
        for m in v:
            if not _METHOD.match(m):
                raise problem("method names like 'orca' or 'orca+cbf_qp' (planner[+filter])", found=m)
        if len(set(v)) != len(v):
            raise problem("each method at most once", found=v)
        return v

    @model_validator(mode="after")
    def _reference_listed(self) -> "SuiteSpec":
        if self.reference is not None and self.methods and self.reference not in self.methods:
            raise problem(f"one of the suite's methods ({', '.join(self.methods)})", key="reference",
                          found=self.reference)
        if len(set(self.seeds)) != len(self.seeds):
            raise problem("each seed at most once", key="seeds", found=self.seeds)
        return self


@dataclass(frozen=True)
class Family:
    """One expanded family of a suite: a loaded scenario and how it was made."""

    label: str  # unique within the suite, e.g. "plaza_crossing" or "random_dynamic/count=8"
    scenario_path: str
    overrides: tuple[str, ...]
    scenario: Scenario
    sweep_key: str | None = None
    sweep_value: Any = None
    fingerprint: str = ""  # sha256 of the resolved scenario: resumed results must match it
    group: str | None = None  # families of one group are also summarised pooled


@dataclass(frozen=True)
class Suite:
    """A loaded suite: its spec, file and expanded families."""

    spec: SuiteSpec
    path: str
    families: tuple[Family, ...]

    @property
    def name(self) -> str:
        return self.spec.name


def scenario_fingerprint(scenario: Scenario) -> str:
    """A stable short hash of a resolved scenario (its JSON dump).

    ``world.layout`` enters only when set (so the hashes of scenarios without one are those from
    before the key), together with the generator's code (``layouts.LAYOUT_CODE``); so do
    ``world.engine`` (only when not ``pymunk``) and ``world.mujoco``.
    """
    data = scenario.model_dump(mode="json")
    if data["world"].get("engine") == "pymunk":  # likewise the engine: 2D scenarios hash as before
        data["world"].pop("engine")
    if data["world"].get("mujoco") is None:
        data["world"].pop("mujoco", None)
    if data["world"].get("layout") is None:
        data["world"].pop("layout", None)
    else:
        from jppd_core.layouts import LAYOUT_CODE

        data["world"]["layout"]["code"] = LAYOUT_CODE
    text = json.dumps(data, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _walk(root: type[BaseModel], loc: Sequence[Any]) -> list[Any]:
    # pydantic locations through this schema are plain key paths (no tagged unions here)
    return [seg for seg in loc if not (isinstance(seg, str) and seg.startswith("function-"))]


def _problems_from(err: ValidationError, lines: dict) -> list[_Problem]:
    found: list[_Problem] = []
    for e in err.errors(include_url=False):
        loc = list(e.get("loc", ()))
        ctx = e.get("ctx") or {}
        if e["type"] == "jppd_problem" and ctx.get("key"):
            loc.append(ctx["key"])
        path = _walk(SuiteSpec, loc)
        if e["type"] == "missing":
            what = "nothing"
        elif e["type"] == "extra_forbidden":
            what = f"unknown key {_short(path[-1] if path else '?')}"
        elif e["type"] == "jppd_problem" and "found" in ctx:
            what = _short(ctx["found"])
        else:
            what = _short(e.get("input"))
        if e["type"] == "jppd_problem":
            expected = str(ctx.get("expected"))
        elif e["type"] == "extra_forbidden":
            expected = f"one of the known keys ({_known_keys(path[:-1])})"
        elif e["type"] == "missing":
            expected = f"a value for {path[-1] if path else 'this key'}"
        else:
            expected = str(e.get("msg", "a valid value")).replace("Input should be ", "")
        found.append(_Problem(_path_text(path), what + _origin(path, lines, {}), expected))
    return found


def _known_keys(path: Sequence[Any]) -> str:
    model: Any = SuiteSpec
    for seg in path:
        if isinstance(seg, int):
            continue
        f = model.model_fields.get(seg) if isinstance(model, type) and issubclass(model, BaseModel) else None
        if f is None:
            break
        tp = f.annotation
        for cand in (FamilySpec, SweepSpec):
            if cand is tp or cand in getattr(tp, "__args__", ()) or str(cand.__name__) in str(tp):
                model = cand
                break
    if isinstance(model, type) and issubclass(model, BaseModel):
        return ", ".join(model.model_fields)
    return "?"


def load_suite_spec(path: str | os.PathLike[str]) -> tuple[SuiteSpec, dict]:
    """Read and validate a suite file (no scenario loaded yet).

    Returns:
        (spec, lines): the validated spec and key path -> line number.
    Raises:
        ConfigError: one line per problem, naming file, key path, found and expected.
    """
    name = os.fspath(path)
    try:
        data, lines, empty = _parse_yaml(_read_text(name))
    except _Problem as p:
        raise ConfigError([p.line(name)]) from None
    if empty or not isinstance(data, dict):
        raise ConfigError([_Problem("(top level)", "an empty file" if empty else _short(data),
                                    "a mapping of suite keys (name, seeds, episodes, methods, "
                                    "reference, families)").line(name)])
    try:
        return SuiteSpec.model_validate(data), lines
    except ValidationError as err:
        raise ConfigError(_summarise(name, _problems_from(err, lines))) from None


def _leaf(key: str) -> str:
    return key.rsplit(".", 1)[-1]


def load_suite(path: str | os.PathLike[str]) -> Suite:
    """Load a suite file and every scenario it names (with overrides and sweeps applied).

    Raises:
        ConfigError: problems in the suite file, or in a scenario (named by its own file, with
            the suite's family entry in front).
    """
    name = os.fspath(path)
    spec, lines = load_suite_spec(name)
    base = Path(name).resolve().parent
    families: list[Family] = []
    problems: list[str] = []
    for i, fam in enumerate(spec.families):
        scen_path = str((base / fam.scenario).resolve()) if not os.path.isabs(fam.scenario) else fam.scenario
        values = fam.sweep.values if fam.sweep is not None else [None]
        for value in values:
            overrides = list(fam.overrides)
            if fam.sweep is not None:
                overrides.append(f"{fam.sweep.key}={json.dumps(value) if isinstance(value, str) else value}")
            try:
                scenario = load_scenario(scen_path, overrides)
            except ConfigError as err:
                where = f"families.{i}" + (f" (sweep value {value!r})" if fam.sweep is not None else "")
                problems += [f"{name}: {where}: {line}" for line in err.lines]
                continue
            label = fam.name or scenario.family
            if fam.sweep is not None:
                label = f"{label}/{_leaf(fam.sweep.key)}={value}"
            families.append(Family(label=label, scenario_path=scen_path, overrides=tuple(overrides),
                                   scenario=scenario, sweep_key=fam.sweep.key if fam.sweep else None,
                                   sweep_value=value, fingerprint=scenario_fingerprint(scenario),
                                   group=fam.group))
    if problems:
        raise ConfigError(problems)
    seen: dict[str, int] = {}
    for f in families:
        seen[f.label] = seen.get(f.label, 0) + 1
    dup = sorted(k for k, v in seen.items() if v > 1)
    if dup:
        raise ConfigError([f"{name}: families: found the label {d!r} more than once; expected unique "
                           f"family labels (set 'name:' on the entries)" for d in dup])
    return Suite(spec=spec, path=name, families=tuple(families))


def parse_methods(text: str | None, suite: Suite) -> list[str]:
    """``--methods a,b+f`` (or the suite's default list) as a list of method names.

    Raises:
        ConfigError: no methods, a malformed name, or a repeated one.
    """
    methods = [m.strip() for m in text.split(",") if m.strip()] if text else list(suite.spec.methods)
    if not methods:
        raise ConfigError([f"--methods: found nothing, and {suite.path} lists no 'methods'; expected "
                           f"a comma-separated list such as straight,orca"])
    bad = [m for m in methods if not _METHOD.match(m)]
    if bad:
        raise ConfigError([f"--methods: found {b!r}; expected planner or planner+filter names "
                           f"(lowercase, e.g. orca+cbf_qp)" for b in bad])
    if len(set(methods)) != len(methods):
        raise ConfigError([f"--methods: found a repeated name in {','.join(methods)}; expected each once"])
    return methods


def split_method(method: str) -> tuple[str, str | None]:
    """``"orca+cbf_qp"`` -> ``("orca", "cbf_qp")``; ``"orca"`` -> ``("orca", None)``."""
    planner, _, filt = method.partition("+")
    return planner, (filt or None)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds``: a count ``5`` (seeds 0..4), a list ``0,2`` (one seed: ``4,``) or a range ``5-9``.

    Raises:
        ConfigError: anything else.
    """
    t = text.strip()
    try:
        if re.fullmatch(r"\d+", t):
            n = int(t)
            if n < 1:
                raise ValueError
            return tuple(range(n))
        m = re.fullmatch(r"(\d+)-(\d+)", t)
        if m and int(m.group(1)) <= int(m.group(2)):
            return tuple(range(int(m.group(1)), int(m.group(2)) + 1))
        if re.fullmatch(r"\d+(,\d+)*,", t) or re.fullmatch(r"\d+(,\d+)+", t):  # "4," is the one seed 4
            seeds = tuple(int(x) for x in t.split(",") if x)
            if len(set(seeds)) == len(seeds):
                return seeds
    except ValueError:
        pass
    raise ConfigError([f"--seeds: found {text!r}; expected a count (5 means seeds 0-4), a list (0,2; "
                       f"the one seed 4 is 4,) or a range (5-9), each seed once"])
