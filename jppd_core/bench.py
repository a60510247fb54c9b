"""Paired benchmark over a suite: ``jppd bench SUITE.yaml --methods a,b,...``.

A method is a planner name, ``planner+filter``, or a variant (``suite.VariantSpec``: a named planner
with parameters, optional filter and tracker; from the suite's ``methods`` or ``--variant
NAME=JSON``). Every method runs the identical episode schedule: family f, suite seed s, episode e has episode
seed ``200 s + e`` and hence the same participants, starts, goals, behaviours and noise for every
method. Each episode's counterfactual twin is computed once, cached under ``OUT/twins/`` and
shared by all methods.

Files in ``OUT``:

- ``episodes.jsonl``: one deterministic record per (method, family, seed, episode); a variant's
  records carry its spec (``variant``), and a resumed run whose spec for that name differs is
  refused (``check_variants``). Each finished
  episode is appended (flush + fsync) as it arrives; on restart the keys already present are
  skipped; at the end the file is rewritten sorted, so two runs give byte-identical files.
- ``timings.jsonl``: wall-clock time and per-stage latency of each episode (never mixed into
  the deterministic results).
- ``run.json``: the suite and scenario fingerprints (a resumed run must match them) and one entry
  per session (start time, methods, protocol, executor, a fingerprint of the loaded jppd code and
  the simulator's fingerprint, ``jppd_core.sim.simulator_fingerprint``, which every episode record
  carries too as ``simulator``; and the plugins loaded, ``plugins.third_party`` naming every
  third-party provider, SAFETY.md rule 8).
- ``summary.json`` / ``summary.md``: tables and paired comparisons (``bench_report``);
  ``timings_summary.json``; figures (``bench_figures``).
- ``.jppd.lock``: held (``outputs.OutputLock``) while a run writes the folder; a second run into
  the same ``OUT`` is refused, a lock left by a killed run is taken over.

A Ctrl-C keeps every finished episode, ends the running jobs at once (pool workers ignore SIGINT
and are terminated by the parent) and says which were dropped; a rerun resumes.
"""

from __future__ import annotations

import hashlib
import heapq
import json
import math
import os
import re
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, TextIO

import numpy as np

from jppd_core.bench_exec import EpisodeKey, FamilyRef, episode_job, make_executor, twin_job
from jppd_core.errors import ConfigError, UserError
from jppd_core.sim import simulator_fingerprint
from jppd_core.streams import episode_seed as derive_seed
from jppd_core.suite import EVALUATION_SEEDS_END, PROTOCOLS, Suite, VariantSpec

KEY_FIELDS = ("method", "family", "seed", "episode")


def record_key(rec: dict[str, Any]) -> tuple[str, str, int, int]:
    return (str(rec["method"]), str(rec["family"]), int(rec["seed"]), int(rec["episode"]))


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class JsonlStore:
    """An append-only JSON-lines file keyed by (method, family, seed, episode).

    Loading keeps every complete line and drops a torn last line (a run killed mid-write), so a
    finished result is never lost and a half-written one is redone.
    """

    def __init__(self, path: Path, repair: bool = True):
        self.path = path
        self.rows: dict[tuple[str, str, int, int], dict[str, Any]] = {}
        self._fh: TextIO | None = None
        if path.exists():
            text = path.read_text()
            good, torn = [], False
            for line in text.splitlines(keepends=True):
                try:
                    if not line.endswith("\n"):
                        raise ValueError("torn line")
                    row = json.loads(line)
                    self.rows[record_key(row)] = row
                    good.append(line)
                except (ValueError, KeyError, TypeError):
                    torn = True
            if torn and repair:  # readers of a directory that a run is writing pass repair=False
                _atomic_write(path, "".join(good))

    def __contains__(self, key: tuple[str, str, int, int]) -> bool:
        return key in self.rows

    def append(self, row: dict[str, Any]) -> None:
        if self._fh is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "a")
        self._fh.write(json.dumps(row, sort_keys=True) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows[record_key(row)] = row

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def finalize(self, order: dict[str, int] | None = None) -> None:
        """Rewrite the file sorted by (family order, method order, seed, episode)."""
        self.close()
        rows = sorted(self.rows.values(), key=lambda r: _sort_key(r, order))
        _atomic_write(self.path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))


def _sort_key(r: dict[str, Any], order: dict[str, int] | None) -> tuple:
    o = order or {}
    return (o.get("f:" + str(r["family"]), 10**6), str(r["family"]), o.get("m:" + str(r["method"]), 10**6),
            str(r["method"]), int(r["seed"]), int(r["episode"]))


class TwinCache:
    """Counterfactual twins on disk, one ``.npz`` per (family, episode seed)."""

    def __init__(self, root: Path):
        self.root = root

    def path(self, fam: FamilyRef, episode_seed: int) -> Path:
        safe = re.sub(r"[^A-Za-z0-9_.-]", "_", fam.label)
        # The simulator's fingerprint too: a twin from another simulator is not this one's.
        return self.root / f"{safe}-{fam.fingerprint}-{simulator_fingerprint()}" / f"{episode_seed:06d}.npz"

    def load(self, fam: FamilyRef, episode_seed: int) -> dict[str, np.ndarray] | None:
        p = self.path(fam, episode_seed)
        if not p.exists():
            return None
        try:
            with np.load(p) as z:
                return {k: z[k].copy() for k in ("positions", "velocities", "active")}
        except (OSError, ValueError, KeyError):
            return None  # a torn file: recompute

    def save(self, fam: FamilyRef, episode_seed: int, twin: dict[str, np.ndarray]) -> None:
        p = self.path(fam, episode_seed)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.stem}.tmp.npz")
        np.savez(tmp, **twin)
        os.replace(tmp, p)


@dataclass
class BenchPlan:
    """What a bench run covers."""

    suite: Suite
    methods: list[str]
    seeds: tuple[int, ...]
    episodes: int
    reference: str
    out: Path
    protocol: str = "suite"
    variants: dict[str, VariantSpec] = field(default_factory=dict)  # the methods that are variants

    def families(self) -> list[FamilyRef]:
        return [FamilyRef(f.label, f.scenario_path, f.overrides, f.fingerprint) for f in self.suite.families]

    def order(self) -> dict[str, int]:
        o = {f"f:{f.label}": i for i, f in enumerate(self.suite.families)}
        o.update({f"m:{m}": i for i, m in enumerate(self.methods)})
        return o

    def manifest(self) -> dict[str, Any]:
        return {"suite": self.suite.name, "suite_file": self.suite.path,
                "families": {f.label: {"fingerprint": f.fingerprint, "scenario": f.scenario_path,
                                       "overrides": list(f.overrides), "sweep_key": f.sweep_key,
                                       "sweep_value": f.sweep_value} for f in self.suite.families}}

    def schedule(self) -> list[tuple[FamilyRef, int, int, int]]:
        """(family, seed, episode, episode seed) in the order they run: episode-major, so an
        interrupted campaign has the same episodes for every method and family."""
        fams = self.families()
        out = []
        for s in self.seeds:
            for e in range(self.episodes):
                for i, fam in enumerate(fams):
                    stride = self.suite.families[i].scenario.seeds.episode_stride
                    out.append((fam, s, e, derive_seed(s, e, stride)))
        return out


def code_fingerprint() -> str:
    """sha256 (16 hex) of the source of every loaded ``jppd*`` module (core and plugins).

    Recorded per session in ``run.json``: a resumed campaign whose code changed says so.
    """
    h = hashlib.sha256()
    for name in sorted(sys.modules):
        mod = sys.modules[name]
        path = getattr(mod, "__file__", None)
        if name.split(".")[0].startswith("jppd") and path and path.endswith(".py") and os.path.exists(path):
            h.update(name.encode())
            h.update(Path(path).read_bytes())
    return h.hexdigest()[:16]


def check_manifest(plan: BenchPlan, session: dict[str, Any] | None = None) -> None:
    """Write ``OUT/run.json``, or check that an existing one describes the same scenarios.

    Raises:
        ConfigError: a family of the same label now resolves to a different scenario.
    """
    path = plan.out / "run.json"
    new = plan.manifest()
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            old = {}
        clash = [lab for lab, f in new["families"].items()
                 if lab in old.get("families", {}) and old["families"][lab].get("fingerprint") != f["fingerprint"]]
        if clash:
            raise ConfigError([f"{path}: family {lab!r} was run with a different scenario (fingerprint "
                               f"{old['families'][lab]['fingerprint']} != {new['families'][lab]['fingerprint']}); "
                               f"expected the same scenarios when resuming, or a fresh --out directory"
                               for lab in clash])
        fams = dict(old.get("families", {}))
        fams.update(new["families"])
        new["families"] = fams
        new["sessions"] = list(old.get("sessions", []))
        codes = {x.get("code") for x in new["sessions"]}
        if session is not None and codes and session.get("code") not in codes:
            print(f"warning: the jppd code differs from the earlier session(s) of {plan.out} "
                  f"(code fingerprint {session.get('code')} vs {sorted(c for c in codes if c)}); "
                  f"results already there were made with the earlier code", file=sys.stderr)
    if session is not None:
        new.setdefault("sessions", []).append(session)
    plan.out.mkdir(parents=True, exist_ok=True)
    _atomic_write(path, json.dumps(new, indent=2, sort_keys=True) + "\n")


def _spec_text(spec: dict[str, Any] | None) -> str:
    return "a plain method (no variant spec)" if spec is None else json.dumps(spec, sort_keys=True)


def check_variants(plan: BenchPlan, records: Iterable[dict[str, Any]]) -> None:
    """Refuse records of a method that ran with another spec than the plan gives it now.

    A variant's records carry its spec (``variant``), a plain method's none; a name whose records
    disagree with the plan would pair episodes of two different methods under one name.

    Raises:
        ConfigError: one line per such method.
    """
    want = {m: (plan.variants[m].spec_record() if m in plan.variants else None) for m in plan.methods}
    found: dict[str, dict[str, Any] | None] = {}
    for r in records:
        m = r.get("method")
        if m in want and m not in found and r.get("variant") != want[m]:
            found[m] = r.get("variant")
    if found:
        raise ConfigError([f"{plan.out / 'episodes.jsonl'}: method {m!r} was run as {_spec_text(spec)}; now it is "
                           f"{_spec_text(want[m])}; expected the same spec when resuming (give the changed "
                           f"variant a new name, or use a fresh --out directory)" for m, spec in found.items()])


@dataclass
class Progress:
    """Done/total with an estimated time left, printed to ``stream``.

    The estimate is per method: each method's remaining episodes times its mean wall time per
    episode (from the episodes finished so far, earlier sessions' ``timings.jsonl`` included; a
    method with none finished yet takes the mean of the others), scaled by this session's elapsed
    time over the wall time of the episodes it finished (parallel workers, twins, overhead).
    Without per-method figures it is elapsed / done x remaining.
    """

    total: int
    stream: TextIO | None = None
    remaining: dict[str, int] = field(default_factory=dict)  # method -> episodes still to run
    walls: dict[str, list[float]] = field(default_factory=dict)  # method -> wall s of finished episodes
    clock: Any = time.perf_counter
    done: int = 0
    session_wall: float = 0.0  # wall s of the episodes finished in this session
    started: float | None = None

    def __post_init__(self) -> None:
        if self.started is None:
            self.started = self.clock()

    def tick(self, text: str, method: str | None = None, wall_s: float | None = None) -> None:
        self.done += 1
        if method is not None:
            self.remaining[method] = max(self.remaining.get(method, 1) - 1, 0)
            if wall_s is not None and math.isfinite(wall_s) and wall_s >= 0:
                self.walls.setdefault(method, []).append(float(wall_s))
                self.session_wall += float(wall_s)
        if self.stream is None:
            return
        elapsed = self.clock() - self.started
        print(f"[{self.done}/{self.total}] {text} ({_dur(elapsed)} elapsed, about {_dur(self.left(elapsed))} left)",
              file=self.stream, flush=True)

    def left(self, elapsed: float) -> float:
        """Estimated seconds to finish the remaining episodes."""
        means = {m: sum(w) / len(w) for m, w in self.walls.items() if w}
        if not means or self.session_wall <= 0 or sum(self.remaining.values()) != self.total - self.done:
            return elapsed / max(self.done, 1) * (self.total - self.done)
        fallback = sum(means.values()) / len(means)
        work = sum(n * means.get(m, fallback) for m, n in self.remaining.items())
        return work * elapsed / self.session_wall


def _dur(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else (f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")


_STDERR: Any = object()  # sys.stderr as it is when called (a captured or replaced stream, too)


def run_plan(plan: BenchPlan, executor: Any, progress_stream: TextIO | None = _STDERR,
             max_new: int | None = None, plugins: dict[str, Any] | None = None) -> dict[str, int]:
    """Run every (method, family, seed, episode) of ``plan`` not already in ``OUT/episodes.jsonl``.

    Args:
        plan: the run.
        executor: from ``bench_exec.make_executor``.
        progress_stream: where progress lines go (None: silent).
        max_new: stop after this many new episodes (tests use it to simulate an interruption).
        plugins: ``Registry.plugin_record()`` of the registry the methods come from (loaded here
            when not given); the session's entry in ``run.json`` names every third-party plugin.
    Returns:
        ``{"done_before": n, "ran": n, "total": n}``.
    """
    if progress_stream is _STDERR:
        progress_stream = sys.stderr
    if plugins is None:
        from jppd_core.registry import Registry

        plugins = Registry.load().plugin_record()
    check_variants(plan, read_jsonl(plan.out / "episodes.jsonl"))  # before anything is written
    check_manifest(plan, {"started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                          "code": code_fingerprint(), "simulator": simulator_fingerprint(),
                          "methods": list(plan.methods),
                          **({"variants": {m: v.spec_record() for m, v in plan.variants.items()}}
                             if plan.variants else {}),
                          "seeds": list(plan.seeds), "episodes": plan.episodes,
                          "executor": getattr(executor, "name", "?"),
                          "workers": int(getattr(executor, "capacity", 1)), "plugins": plugins})
    store = JsonlStore(plan.out / "episodes.jsonl")
    timings = JsonlStore(plan.out / "timings.jsonl")
    twins = TwinCache(plan.out / "twins")
    groups: deque = deque()
    total = 0
    for fam, s, e, es in plan.schedule():
        todo = [m for m in plan.methods if (m, fam.label, s, e) not in store]
        total += len(plan.methods)
        if todo:
            groups.append((fam, s, e, es, todo))
    done_before = sum(1 for fam, s, e, es in plan.schedule() for m in plan.methods if (m, fam.label, s, e) in store)
    pending = sum(len(g[4]) for g in groups)
    remaining: dict[str, int] = {m: 0 for m in plan.methods}
    for g in groups:
        for m in g[4]:
            remaining[m] += 1
    walls: dict[str, list[float]] = {}
    for key, t in timings.rows.items():  # earlier sessions' finished episodes
        if key in store and isinstance(t.get("wall_s"), (int, float)):
            walls.setdefault(key[0], []).append(float(t["wall_s"]))
    progress = Progress(pending, progress_stream, remaining, walls)
    if progress_stream is not None:
        print(f"{plan.suite.name}: {len(plan.methods)} method(s) x {len(plan.suite.families)} famil"
              f"{'y' if len(plan.suite.families) == 1 else 'ies'} x {len(plan.seeds)} seed(s) x "
              f"{plan.episodes} episode(s) = {total} episodes; {done_before} already in {plan.out}, "
              f"{pending} to run on {executor.name}", file=progress_stream, flush=True)
    # ready episode jobs, ordered by their place in the schedule (episode-major, then method)
    ready: list[tuple[int, int, EpisodeKey, FamilyRef, int, dict]] = []
    inflight: dict[Any, tuple] = {}
    workers = max(1, int(getattr(executor, "capacity", 1)))
    capacity = workers + 1 if workers > 1 else 1  # one queued job keeps parallel workers busy
    method_index = {m: i for i, m in enumerate(plan.methods)}
    gi = 0
    ran = 0

    def queue(g: int, fam: FamilyRef, s: int, e: int, es: int, todo: list[str], twin: dict) -> None:
        for m in todo:
            heapq.heappush(ready, (g, method_index[m], EpisodeKey(m, fam.label, s, e), fam, es, twin))

    def collect(h: Any) -> None:
        nonlocal ran
        info = inflight.pop(h)
        try:
            result = executor.result(h)
        except Exception as exc:
            what = (f"the twin of {info[2].label} episode seed {info[5]}" if info[0] == "twin"
                    else f"{info[1].method} on {info[1].family} seed {info[1].seed} episode {info[1].episode}")
            raise RuntimeError(f"jppd bench: {what} failed: {type(exc).__name__}: {exc}; finished episodes "
                               f"are kept in {plan.out}, rerun to resume") from exc
        if info[0] == "twin":
            _, g, fam, s, e, es, todo = info
            twins.save(fam, es, result)
            queue(g, fam, s, e, es, todo, result)
            return
        _, key, fam, es = info
        record, timing = result
        timings.append(timing)
        store.append(record)
        ran += 1
        progress.tick(f"{key.method} {key.family} seed {key.seed} episode {key.episode} "
                      f"(episode seed {es}): {_outcome(record)}", key.method, timing.get("wall_s"))

    try:
        while groups or ready or inflight:
            while len(inflight) < capacity and (ready or groups):
                if max_new is not None and ran + sum(1 for v in inflight.values() if v[0] == "ep") >= max_new:
                    break
                if ready:  # finish started episodes before starting new twins
                    _, _, key, fam, es, twin = heapq.heappop(ready)
                    variant = plan.variants.get(key.method)
                    job = (key, fam, es, twin) if variant is None else (key, fam, es, twin, variant)
                    inflight[executor.submit(episode_job, *job)] = ("ep", key, fam, es)
                    continue
                if not groups:
                    break
                fam, s, e, es, todo = groups.popleft()
                gi += 1
                twin = twins.load(fam, es)
                if twin is None:
                    inflight[executor.submit(twin_job, fam, es)] = ("twin", gi - 1, fam, s, e, es, todo)
                else:
                    queue(gi - 1, fam, s, e, es, todo, twin)
            if not inflight:
                break
            for h in executor.wait_any(list(inflight)):
                collect(h)
                if max_new is not None and ran >= max_new:
                    groups.clear()
                    ready.clear()
    except KeyboardInterrupt:
        # keep what finished while the interrupt arrived, end the rest now (waiting for them only
        # to throw them away took a minute or more), say what was dropped, then let it propagate
        for h in executor.done_now(list(inflight)):
            try:
                collect(h)
            except Exception:
                pass
        dropped = [_job_text(info) for info in inflight.values()]
        abandon = getattr(executor, "abandon", None)
        if abandon is not None:
            abandon()
        shown = "; ".join(dropped[:6]) + (f" and {len(dropped) - 6} more" if len(dropped) > 6 else "")
        print(f"interrupted: kept {ran} episode(s) finished in this session ({len(store.rows)} in "
              f"{plan.out / 'episodes.jsonl'}); dropped {len(dropped)} running job(s){': ' + shown if dropped else ''}; "
              f"rerun the same command to resume", file=sys.stderr, flush=True)
        raise
    finally:
        store.finalize(plan.order())
        timings.finalize(plan.order())
    return {"done_before": done_before, "ran": ran, "total": total}


def _job_text(info: tuple) -> str:
    """An in-flight job of ``run_plan`` in words."""
    if info[0] == "twin":
        return f"the twin of {info[2].label} seed {info[3]} episode {info[4]} (episode seed {info[5]})"
    key = info[1]
    return f"{key.method} {key.family} seed {key.seed} episode {key.episode}"


def _outcome(rec: dict[str, Any]) -> str:
    for k in ("collision", "success", "timeout"):
        if rec.get(k):
            return k
    return "?"


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return list(JsonlStore(path, repair=False).rows.values())


def resolve_plan(suite: Suite, methods: list[str], seeds: tuple[int, ...] | None, episodes: int | None,
                 reference: str | None, out: Path, protocol: str = "suite",
                 variants: dict[str, VariantSpec] | None = None, tuning: bool = False) -> BenchPlan:
    """Combine the suite's defaults, ``--protocol`` and explicit ``--seeds/--episodes``.

    Args:
        variants: the methods that are variants (``suite.resolve_methods``).
        tuning: a tuning run (``--tuning``, or the suite's ``tuning: true``): every episode seed
            must lie in the tuning range (>= 1000, EVALUATION.md), never an evaluation seed.
    Raises:
        UserError: a reference that is not among the methods, more than 200 episodes, or a
            tuning run with a seed that reaches evaluation episode seeds.
    """
    if protocol == "suite":
        p_seeds, p_eps = tuple(suite.spec.seeds), suite.spec.episodes
    elif protocol in PROTOCOLS:
        p_seeds, p_eps = PROTOCOLS[protocol]
    else:
        raise UserError([f"--protocol: found {protocol!r}; expected suite, {', '.join(PROTOCOLS)}"])
    seeds = seeds if seeds is not None else p_seeds
    episodes = episodes if episodes is not None else p_eps
    stride = min(f.scenario.seeds.episode_stride for f in suite.families)
    if episodes > stride:
        raise UserError([f"--episodes: found {episodes}; expected at most {stride} (the episode stride: "
                         f"more would reuse the next seed's episode seeds)"])
    if tuning or suite.spec.tuning:
        check_tuning_seeds(suite, tuple(seeds))
    ref = reference or suite.spec.reference
    if ref is None or ref not in methods:
        if reference is not None:
            raise UserError([f"--reference: found {reference!r}; expected one of the methods "
                             f"({', '.join(methods)})"])
        ref = methods[0]
    return BenchPlan(suite, methods, tuple(seeds), int(episodes), ref, out, protocol, dict(variants or {}))


def check_tuning_seeds(suite: Suite, seeds: tuple[int, ...]) -> None:
    """Refuse suite seeds whose episode seeds (``stride * s + e``) reach below 1000 in any family.

    Raises:
        UserError: one line naming the seeds and the smallest allowed one.
    """
    stride = min(f.scenario.seeds.episode_stride for f in suite.families)
    low = [s for s in seeds if derive_seed(s, 0, stride) < EVALUATION_SEEDS_END]
    if low:
        first = -(-EVALUATION_SEEDS_END // stride)
        raise UserError([f"--seeds: found suite seed(s) {', '.join(map(str, low))}, which give evaluation episode "
                         f"seeds (0-{EVALUATION_SEEDS_END - 1}, EVALUATION.md); expected suite seeds of {first} or "
                         f"more in a tuning run (--tuning, or the suite's tuning: true)"])


def check_methods(methods: Iterable[str], variants: dict[str, VariantSpec] | None = None,
                  suite: Suite | None = None, where: dict[str, str] | None = None) -> Any:
    """Fail before any work when a planner or filter name is not registered, or a variant's
    parameters are refused; the registry.

    A variant's components are checked through the registry (one line per bad key, named
    ``WHERE: planner.params.KEY``), then its stack is built once on the suite's first family, so a
    variant that cannot run fails here rather than in its first episode.

    Args:
        where: per variant, how the message names it (default ``--variant NAME``).
    """
    from jppd_core.errors import JppdError
    from jppd_core.registry import Registry
    from jppd_core.suite import split_method

    registry = Registry.load()
    variants = variants or {}
    for m in methods:
        if m in variants:
            continue
        planner, filt = split_method(m)
        registry.info("planner", planner)
        if filt is not None:
            registry.info("safety_filter", filt)
    problems: list[str] = []
    for m, v in variants.items():
        at = (where or {}).get(m, f"--variant {m}")
        bad = False
        for kind, key in (("planner", "planner"), ("safety_filter", "filter"), ("tracker", "tracker")):
            name = getattr(v, key)
            if name is None:
                continue
            params = v.params if key == "planner" else getattr(v, f"{key}_params")
            try:
                registry.validate_params(kind, name, params, key_path=f"{at}: {key}")
            except JppdError as exc:  # keep the problem lines, not the list of registered names
                problems += [line for line in exc.lines if line.startswith(at)] or exc.lines[:1]
                bad = True
        if not bad and suite is not None:
            from jppd_core.loop import build_stack

            try:
                build_stack(suite.families[0].scenario, registry, overrides=v.overrides())
            except JppdError as exc:
                problems += [f"{at}: {line}" for line in exc.lines[:1]]
    if problems:
        raise UserError(problems)
    return registry


def _reexec_isolated(args: Any) -> None:
    """Run this same command again in a private network namespace (loopback only), where a local
    Ray instance cannot be reached from the network; a no-op when already there."""
    from jppd_core.net_isolation import isolated_command, loopback_only

    if loopback_only():
        return
    command = isolated_command([sys.executable, "-m", "jppd_core.cli", *args.argv])
    print("note: --executor ray runs in a private network namespace (loopback only)", file=sys.stderr, flush=True)
    sys.stdout.flush()
    os.execvp(command[0], command)


def main_bench(args: Any) -> int:
    """The ``jppd bench`` command (arguments from ``cli.build_parser``)."""
    from jppd_core import bench_report
    from jppd_core.outputs import OutputLock, ensure_writable_dir
    from jppd_core.streams import describe_episode_seeds
    from jppd_core.suite import load_suite, parse_seeds, resolve_methods

    if args.executor == "ray" and not args.ray_address and not args.summarize_only:
        _reexec_isolated(args)
    suite = load_suite(args.suite)
    methods, variants = resolve_methods(args.methods, getattr(args, "variant", None) or [], suite)
    seeds = parse_seeds(args.seeds) if args.seeds is not None else None
    if args.episodes is not None and args.episodes < 1:
        raise UserError(["--episodes: expected a positive integer"])
    out = Path(args.out) if args.out else Path("runs") / suite.name
    tuning = bool(getattr(args, "tuning", False)) or suite.spec.tuning
    plan = resolve_plan(suite, methods, seeds, args.episodes, args.reference, out, args.protocol,
                        variants, tuning=tuning)
    if plan.reference != (args.reference or suite.spec.reference):
        print(f"note: reference method {plan.reference} (the suite's is not among --methods)", file=sys.stderr)
    if any(s >= 5 for s in plan.seeds) and not tuning:
        print(f"note: seeds {[s for s in plan.seeds if s >= 5]} give episode seeds >= 1000 (the tuning "
              f"range, EVALUATION.md)", file=sys.stderr)
    if args.summarize_only and not (out / "episodes.jsonl").is_file():
        raise UserError(f"--summarize-only: found no {out / 'episodes.jsonl'}; expected the --out folder of an "
                        f"earlier jppd bench run of this suite")
    if args.summarize_only:
        check_variants(plan, read_jsonl(out / "episodes.jsonl"))
    if not args.summarize_only:
        strides = {f.scenario.seeds.episode_stride for f in suite.families}
        print(f"seeds: {describe_episode_seeds(plan.seeds, plan.episodes, strides)}", file=sys.stderr, flush=True)
        from jppd_core.cli import note_third_party

        cli_names = {item.partition("=")[0].strip() for item in getattr(args, "variant", None) or []}
        where = {m: (f"--variant {m.partition('+')[0]}" if m.partition("+")[0] in cli_names
                     else f"{suite.path}: methods.{m.partition('+')[0]}") for m in variants}
        registry = check_methods(methods, variants, suite, where)
        note_third_party(registry)
        ensure_writable_dir(out, "--out" if args.out else "the default output folder")  # before any episode
        lock = OutputLock(out, "jppd " + " ".join(getattr(args, "argv", None) or ["bench", str(args.suite)]))
        try:
            executor = make_executor(args.executor, max(1, args.workers), getattr(args, "ray_address", None))
            try:
                stats = run_plan(plan, executor, plugins=registry.plugin_record())
            finally:
                executor.shutdown()
            print(f"ran {stats['ran']} episode(s); {stats['done_before']} were already done", file=sys.stderr)
            report = bench_report.write_report(plan, n_boot=args.n_boot, figures=not args.no_figures)
        finally:
            lock.release()
    else:
        report = bench_report.write_report(plan, n_boot=args.n_boot, figures=not args.no_figures)
    print(report["text"])
    from jppd_core.summary import format_flags, summarize

    rows = read_jsonl(out / "episodes.jsonl")
    for line in format_flags(summarize(rows)):  # per method and family in summary.json too
        print(line)
    print(f"results in {out}/ (episodes.jsonl, timings.jsonl, summary.json, summary.md, "
          f"timings_summary.json{', figures' if not args.no_figures else ''})", file=sys.stderr)
    return 0
