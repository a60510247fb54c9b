"""Benchmark suite files: schema, loading and expansion into families.

A suite file names scenario families (scenario files with optional ``--set``-style overrides and an
optional sweep of one key), the seeds and episodes of its default protocol, and optionally a
default method list and the reference method of the paired comparisons::

    name: aggregate
    seeds: [0]            # suite seeds s; episode seed = 200 s + e
    episodes: 50          # episodes e = 0 .. E-1 per family and seed
    methods: [straight, orca]  # or variants: {name: w0, planner: jppd, params: {w_consistency: 0.0}}
    reference: orca
    tuning: false         # true: refuse suite seeds that reach evaluation episode seeds (< 1000)
    families:
      - scenario: ../random_dynamic.yaml      # relative to the suite file
        name: random_dynamic                  # label (default: the scenario's family)
        overrides: [episode.time_limit=60]
        sweep: {key: participants.scripted.count, values: [2, 4, 8, 12, 16]}
        group: aggregate                      # optional: also summarised pooled with its group

A method is a registered planner (``orca``), ``planner+filter`` (``orca+cbf_qp``), or a *variant*:
a named planner with parameters and optionally a safety filter and a tracker (``VariantSpec``),
declared in ``methods`` as a mapping or on the command line with ``--variant NAME=JSON``; a declared
variant ``v`` can also run behind a filter as ``v+cbf_qp``.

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
from typing import Annotated, Any, Sequence, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    ValidationError,
    Tag,
    field_validator,
    model_validator,
)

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
_VARIANT_NAME = re.compile(r"^[a-z0-9_][a-z0-9_.-]*$")  # no '+': that joins a method to a filter
_COMPONENT = r"^[a-z][a-z0-9_]*$"  # a registered component name (config.ComponentSpec.type)
_LABEL = re.compile(r"^[A-Za-z0-9_\-./=]+$")
# Episode seeds below this are evaluation seeds; tuning uses the ones above (EVALUATION.md).
EVALUATION_SEEDS_END = 1000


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


class VariantSpec(_Strict):
    """A named method: a planner with parameters, optionally behind a safety filter and with a
    tracker other than the scenario's. Everything not named here is the scenario's stack."""

    name: str = Field(min_length=1, max_length=64)
    planner: str = Field(min_length=1, max_length=64, pattern=_COMPONENT)
    params: dict[str, Any] = Field(default_factory=dict)
    filter: str | None = Field(default=None, min_length=1, max_length=64, pattern=_COMPONENT)
    filter_params: dict[str, Any] = Field(default_factory=dict)
    tracker: str | None = Field(default=None, min_length=1, max_length=64, pattern=_COMPONENT)
    tracker_params: dict[str, Any] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not _VARIANT_NAME.match(v):
            raise problem("a name of lowercase letters, digits and _.- (no '+')", found=v)
        return v

    @model_validator(mode="after")
    def _params_need_a_component(self) -> "VariantSpec":
        for kind in ("filter", "tracker"):
            if getattr(self, f"{kind}_params") and getattr(self, kind) is None:
                raise problem(f"{kind}_params only together with {kind}", key=f"{kind}_params",
                              found=getattr(self, f"{kind}_params"))
        return self

    def spec_record(self) -> dict[str, Any]:
        """The spec as every episode record of this variant carries it (keys at their default
        left out), compared when a run resumes."""
        out: dict[str, Any] = {"planner": self.planner, "params": dict(self.params)}
        for kind in ("filter", "tracker"):
            if getattr(self, kind) is not None:
                out[kind] = getattr(self, kind)
                if getattr(self, f"{kind}_params"):
                    out[f"{kind}_params"] = dict(getattr(self, f"{kind}_params"))
        return out

    def overrides(self) -> dict[str, Any]:
        """``build_stack`` overrides: the stack entries this variant replaces."""
        from jppd_core.config import ComponentSpec

        out = {"planner": ComponentSpec(type=self.planner, params=dict(self.params))}
        if self.filter is not None:
            out["safety_filter"] = ComponentSpec(type=self.filter, params=dict(self.filter_params))
        if self.tracker is not None:
            out["tracker"] = ComponentSpec(type=self.tracker, params=dict(self.tracker_params))
        return out


# A suite's method entry: a name (str) or a variant (mapping), told apart before validation so that
# a problem names the variant's own key (methods.1.params), not both union branches.
MethodEntry = Annotated[Union[Annotated[str, Tag("name")], Annotated[VariantSpec, Tag("variant")]],
                        Discriminator(lambda v: "name" if isinstance(v, str) else "variant")]


def entry_name(entry: "str | VariantSpec") -> str:
    return entry if isinstance(entry, str) else entry.name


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
    methods: list[MethodEntry] = Field(default_factory=list, max_length=64)
    reference: str | None = None
    tuning: bool = False  # a tuning suite: every episode seed must be >= EVALUATION_SEEDS_END
    families: list[FamilySpec] = Field(min_length=1, max_length=64)

    @field_validator("methods")
    @classmethod
    def _methods(cls, v: list[Any]) -> list[Any]:
        variants = {m.name for m in v if isinstance(m, VariantSpec)}
        for m in v:
            if isinstance(m, str) and not _METHOD.match(m) and m.partition("+")[0] not in variants:
                raise problem("method names like 'orca' or 'orca+cbf_qp' (planner[+filter]) or variant "
                              "mappings {name, planner, params, filter, tracker}", found=m)
        names = [entry_name(m) for m in v]
        if len(set(names)) != len(names):
            raise problem("each method at most once", found=names)
        return v

    @property
    def method_names(self) -> list[str]:
        return [entry_name(m) for m in self.methods]

    @model_validator(mode="after")
    def _reference_listed(self) -> "SuiteSpec":
        names = self.method_names
        if self.reference is not None and names and self.reference not in names:
            raise problem(f"one of the suite's methods ({', '.join(names)})", key="reference",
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
    # pydantic locations through this schema are key paths, plus the tag of a method entry
    # (methods.1.variant.planner): dropped, the user wrote no such key
    out = [seg for seg in loc if not (isinstance(seg, str) and seg.startswith("function-"))]
    if len(out) >= 3 and out[0] == "methods" and isinstance(out[1], int) and out[2] in ("name", "variant"):
        del out[2]
    return out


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
        elif e["type"] == "model_type" and len(path) == 2 and path[0] == "methods":
            expected = "a method name or a variant mapping {name, planner, params, filter, tracker}"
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
        for cand in (FamilySpec, SweepSpec, VariantSpec):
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


def parse_variant_args(items: Sequence[str]) -> tuple[dict[str, VariantSpec], list[str]]:
    """``--variant NAME=JSON`` items (JSON: the variant's keys without ``name``).

    Returns:
        (variants by name, one line per problem, each naming the variant and the key).
    """
    out: dict[str, VariantSpec] = {}
    problems: list[str] = []
    example = '{"planner": "jppd", "params": {"steps": 5}}'
    for item in items:
        name, sep, text = (x.strip() for x in item.partition("="))
        if not sep or not name:
            problems.append(f"--variant: found {_short(item)}; expected NAME='{example}'")
            continue
        where = f"--variant {name}"
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            problems.append(f"{where}: found {_short(text)} ({exc.msg}); expected a JSON object such as {example}")
            continue
        if not isinstance(data, dict):
            problems.append(f"{where}: found {_short(data)}; expected a JSON object such as {example}")
        elif "name" in data:
            problems.append(f"{where}: name: found {_short(data['name'])}; expected the name before '=' only")
        elif name in out:
            problems.append(f"{where}: found this name twice; expected each --variant name once")
        else:
            try:
                out[name] = VariantSpec.model_validate({"name": name, **data})
            except ValidationError as err:
                problems += [f"{where}: {line}" for line in _variant_problems(err)]
    return out, problems


def _variant_problems(err: ValidationError) -> list[str]:
    """``key: found X; expected Y`` per error of a ``VariantSpec`` (keys relative to the variant)."""
    known = ", ".join(k for k in VariantSpec.model_fields if k != "name")
    lines = []
    for e in err.errors(include_url=False):
        loc = [str(x) for x in e.get("loc", ())]
        ctx = e.get("ctx") or {}
        if e["type"] == "jppd_problem" and ctx.get("key"):
            loc.append(ctx["key"])
        if e["type"] == "extra_forbidden":
            found, expected = f"unknown key {loc[-1]}", f"one of the known keys ({known})"
        elif e["type"] == "missing":
            found, expected = "nothing", f"a value for {loc[-1]}"
        elif e["type"] == "jppd_problem":
            found, expected = _short(ctx.get("found")), str(ctx.get("expected"))
        else:
            found, expected = _short(e.get("input")), str(e.get("msg", "a valid value")).replace("Input should be ", "")
        lines.append(f"{'.'.join(loc) or '(top level)'}: found {found}; expected {expected}")
    return lines


def resolve_methods(text: str | None, variant_items: Sequence[str], suite: Suite
                    ) -> tuple[list[str], dict[str, VariantSpec]]:
    """The methods of a run and the variants among them.

    ``--methods`` (else the suite's ``methods``) names them; every ``--variant`` not listed there is
    added after them, and replaces a suite variant of the same name. ``VARIANT+FILTER`` is the
    variant behind that filter (a variant with a filter of its own takes none).

    Returns:
        (method names in order, {name: VariantSpec} for each that is a variant).
    Raises:
        ConfigError: one line per problem (no methods, a malformed name or variant, a repeated one).
    """
    variants = {m.name: m for m in suite.spec.methods if isinstance(m, VariantSpec)}
    cli, problems = parse_variant_args(variant_items)
    variants.update(cli)
    names = [m.strip() for m in text.split(",") if m.strip()] if text else suite.spec.method_names
    names += [n for n in cli if n not in names]
    if not names and not problems:
        raise ConfigError([f"--methods: found nothing, and {suite.path} lists no 'methods'; expected "
                           f"a comma-separated list such as straight,orca"])
    for m in names:
        base, _, filt = m.partition("+")
        if m in variants:
            continue
        if filt and base in variants and re.fullmatch(r"[a-z0-9_]+", filt):
            if variants[base].filter is not None:
                problems.append(f"--methods: found {m!r}; the variant {base!r} already runs behind "
                                f"{variants[base].filter!r}; expected {base} alone")
            else:
                variants[m] = variants[base].model_copy(update={"name": m, "filter": filt})
        elif not _METHOD.match(m):
            problems.append(f"--methods: found {m!r}; expected planner or planner+filter names "
                            f"(lowercase, e.g. orca+cbf_qp) or a declared variant (--variant NAME=JSON)")
    if len(set(names)) != len(names):
        problems.append(f"--methods: found a repeated name in {','.join(names)}; expected each once")
    if problems:
        raise ConfigError(problems)
    return names, {n: variants[n] for n in names if n in variants}


def parse_methods(text: str | None, suite: Suite) -> list[str]:
    """``--methods a,b+f`` (or the suite's default list) as a list of method names.

    Raises:
        ConfigError: no methods, a malformed name, or a repeated one.
    """
    return resolve_methods(text, (), suite)[0]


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
