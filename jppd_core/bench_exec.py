"""Benchmark jobs and the executors that run them (serial, process pool, Ray).

A job is a plain picklable description: either the counterfactual twin of one episode
(``twin_job``) or one method on one episode with that twin (``episode_job``; a variant travels as
its ``suite.VariantSpec``). Workers load the
scenario and build the stack themselves (cached per process), pin torch/BLAS threads to 1 and
return plain dicts, so the same job gives the same record on any executor and worker count.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from jppd_core.history import ParticipantTrace

# Thread pools of BLAS / OpenMP / torch: one thread per worker, so results and timings do not
# depend on how many workers share the machine.
THREAD_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "BLIS_NUM_THREADS": "1",
}

# Latency histogram: log-spaced bins of ratio 1.02 (about 1 % resolution) from 1 us.
_HIST_BASE_S = 1e-6
_HIST_LOG_RATIO = float(np.log(1.02))


@dataclass(frozen=True)
class FamilyRef:
    """How a worker rebuilds a suite family: scenario file, overrides, expected fingerprint."""

    label: str
    scenario_path: str
    overrides: tuple[str, ...]
    fingerprint: str


@dataclass(frozen=True)
class EpisodeKey:
    """The identity of one result: (method, family, seed, episode)."""

    method: str
    family: str
    seed: int
    episode: int

    def as_tuple(self) -> tuple[str, str, int, int]:
        return (self.method, self.family, self.seed, self.episode)


def _process_worker_init() -> None:
    """A pool worker: threads pinned, and Ctrl-C left to the parent (which ends the workers
    itself; a worker that also took the SIGINT would die mid-job with a traceback)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    pin_threads()


def pin_threads() -> None:
    """Worker initialiser: one BLAS/OpenMP/torch thread (env vars before any import uses them)."""
    os.environ.update(THREAD_ENV)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


class _WorkerCache:
    """Per-process cache of the registry, scenarios and stacks (stacks are reset every episode)."""

    def __init__(self) -> None:
        self.registry: Any = None
        self.scenarios: dict[tuple[str, tuple[str, ...]], Any] = {}
        self.stacks: dict[tuple[str, str, str], Any] = {}

    def scenario(self, fam: FamilyRef) -> Any:
        from jppd_core.errors import ConfigError
        from jppd_core.scenario_loading import load_scenario
        from jppd_core.suite import scenario_fingerprint

        key = (fam.scenario_path, fam.overrides)
        if key not in self.scenarios:
            sc = load_scenario(fam.scenario_path, fam.overrides)
            if scenario_fingerprint(sc) != fam.fingerprint:
                raise ConfigError([f"{fam.scenario_path}: the scenario changed while the benchmark ran "
                                   f"(fingerprint {scenario_fingerprint(sc)} != {fam.fingerprint}); "
                                   f"expected an unchanged file"])
            self.scenarios[key] = sc
        return self.scenarios[key]

    def stack(self, fam: FamilyRef, method: str, variant: Any = None) -> Any:
        """The stack of ``method`` (a ``planner[+filter]`` name, or the ``suite.VariantSpec``
        ``variant``) on the family's scenario."""
        from jppd_core import config
        from jppd_core.loop import build_stack
        from jppd_core.registry import Registry
        from jppd_core.suite import split_method

        # the spec is part of the key: one worker may serve two sessions with a changed variant
        key = (fam.label, method, "" if variant is None else json.dumps(variant.spec_record(), sort_keys=True))
        if key not in self.stacks:
            if self.registry is None:
                self.registry = Registry.load()
            if variant is not None:
                overrides = variant.overrides()
            else:
                planner, filt = split_method(method)
                overrides = {"planner": config.ComponentSpec(type=planner)}
                if filt is not None:
                    overrides["safety_filter"] = config.ComponentSpec(type=filt)
            self.stacks[key] = build_stack(self.scenario(fam), self.registry, overrides=overrides)
            pin_threads()  # a plugin may have imported torch while building
        return self.stacks[key]


_CACHE: _WorkerCache | None = None


def _cache() -> _WorkerCache:
    global _CACHE
    if _CACHE is None:
        _CACHE = _WorkerCache()
    return _CACHE


def twin_job(fam: FamilyRef, episode_seed: int) -> dict[str, np.ndarray]:
    """The counterfactual twin of one episode as arrays (positions, velocities, active)."""
    from jppd_core.loop import simulate_participants

    trace = simulate_participants(_cache().scenario(fam), episode_seed, mode="twin")
    return {"positions": trace.positions, "velocities": trace.velocities, "active": trace.active}


def latency_histogram(samples_s: np.ndarray) -> dict[str, int]:
    """Sparse log-bin histogram ``{bin: count}`` of latencies [s] (bin i covers 1.02^i us)."""
    x = np.asarray(samples_s, dtype=float).ravel()
    x = x[np.isfinite(x) & (x > 0)]
    if x.size == 0:
        return {}
    idx = np.floor(np.log(np.maximum(x, _HIST_BASE_S) / _HIST_BASE_S) / _HIST_LOG_RATIO).astype(int)
    bins, counts = np.unique(idx, return_counts=True)
    return {str(int(b)): int(c) for b, c in zip(bins, counts)}


def histogram_quantile(hist: dict[str, int], q: float) -> float | None:
    """Quantile ``q`` in [0, 1] of a merged latency histogram, in ms (bin geometric centre)."""
    if not hist:
        return None
    bins = np.array(sorted(int(b) for b in hist))
    counts = np.array([hist[str(b)] for b in bins], dtype=float)
    cum = np.cumsum(counts)
    i = int(np.searchsorted(cum, q * cum[-1], side="left"))
    i = min(i, len(bins) - 1)
    return float(_HIST_BASE_S * np.exp((bins[i] + 0.5) * _HIST_LOG_RATIO) * 1e3)


def episode_job(key: EpisodeKey, fam: FamilyRef, episode_seed: int,
                twin: dict[str, np.ndarray], variant: Any = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run one method on one episode with the shared twin.

    Args:
        variant: the method's ``suite.VariantSpec`` when it is a variant (None: a plain
            ``planner[+filter]`` name).
    Returns:
        (record, timing): the deterministic episode record (``runner.episode_record`` plus the
        method, suite family and scenario fingerprint; a variant's also its spec as ``variant``)
        and its wall-clock timings.
    """
    from jppd_core.loop import ClosedLoop
    from jppd_core.metrics import latency_summary
    from jppd_core.runner import episode_record

    cache = _cache()
    scenario = cache.scenario(fam)
    stack = cache.stack(fam, key.method, variant)
    trace = ParticipantTrace(positions=twin["positions"], velocities=twin["velocities"], active=twin["active"])
    started = time.perf_counter()
    history = ClosedLoop(scenario, stack).run(episode_seed, twin=trace)
    wall = time.perf_counter() - started
    record = episode_record(history, scenario, key.seed, key.episode)
    record.update({"method": key.method, "family": fam.label, "scenario_family": scenario.family,
                   "fingerprint": fam.fingerprint})
    if variant is not None:  # plain methods' records stay as they were
        record["variant"] = variant.spec_record()
    timing = {"method": key.method, "family": fam.label, "seed": key.seed, "episode": key.episode,
              "episode_seed": episode_seed, "wall_s": wall, "steps": int(len(history.times)),
              "stages": latency_summary(history),
              "hist": {s: latency_histogram(v) for s, v in sorted(history.latencies.items())}}
    return record, timing


# ------------------------------------------------------------------------------- executors
class SerialExecutor:
    """Runs each job in this process when submitted (one worker, no pickling)."""

    name = "serial"
    capacity = 1

    def __init__(self) -> None:
        pin_threads()

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # surfaced by result(), like a pool's future
            if isinstance(exc, KeyboardInterrupt):
                raise
            fut.set_exception(exc)
        return fut

    def wait_any(self, handles: list[Any]) -> list[Any]:
        return list(handles)

    def done_now(self, handles: list[Any]) -> list[Any]:
        return list(handles)

    @staticmethod
    def result(handle: Any) -> Any:
        return handle.result()

    def shutdown(self) -> None:
        pass


class ProcessExecutor:
    """A process pool (spawned workers, threads pinned by the initialiser)."""

    name = "local"

    def __init__(self, workers: int):
        os.environ.update(THREAD_ENV)  # spawned children inherit it before importing numpy
        self.capacity = workers
        self.pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                           initializer=_process_worker_init)

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        return self.pool.submit(fn, *args)

    def wait_any(self, handles: list[Any]) -> list[Any]:
        done, _ = cf.wait(handles, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def done_now(self, handles: list[Any]) -> list[Any]:
        return [h for h in handles if h.done() and not h.cancelled()]

    @staticmethod
    def result(handle: Any) -> Any:
        return handle.result()

    def shutdown(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)

    def abandon(self) -> None:
        """End the workers now, running jobs and all (after a Ctrl-C: their results would be
        waited for at exit and then thrown away)."""
        self.pool.shutdown(wait=False, cancel_futures=True)
        # every child, including a worker still starting (not yet in the pool's table on a loaded
        # machine): one left running would be waited for at exit for the whole of its job
        deadline = time.monotonic() + 2.0
        while True:
            procs = {id(p): p for p in [*(getattr(self.pool, "_processes", None) or {}).values(),
                                        *multiprocessing.active_children()]}
            for proc in procs.values():
                try:
                    proc.terminate()
                except (OSError, AttributeError, ValueError):
                    pass
            if not multiprocessing.active_children() or time.monotonic() > deadline:
                break
            time.sleep(0.05)


def _ray_call(fn: Callable[..., Any], *args: Any) -> Any:
    pin_threads()
    return fn(*args)


class RayExecutor:
    """The same jobs as Ray tasks (one CPU each).

    Args:
        workers: CPUs of a local instance (ignored with ``address``).
        address: an existing cluster (``ray.init(address=...)``), secured by whoever runs it; None
            starts a local instance with usage stats and dashboard off, only in a network namespace
            whose one interface is loopback, and audits its listening sockets before any job.
    Raises:
        UserError: ray is not installed, the network is not private, or a socket is exposed.
    """

    name = "ray"

    def __init__(self, workers: int, address: str | None = None):
        try:
            import ray
        except ImportError:
            from jppd_core.errors import UserError

            raise UserError(["--executor ray: the ray package is not installed; "
                             "install it with `pip install 'ray[default]'`"]) from None
        self.ray = ray
        self.capacity = workers
        self._refs: dict[int, tuple[dict, Any]] = {}
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        runtime_env = {"env_vars": {**THREAD_ENV, "RAY_USAGE_STATS_ENABLED": "0"}}
        self.started = not ray.is_initialized()
        if self.started:
            if address:
                ray.init(address=address, log_to_driver=False, runtime_env=runtime_env)
            else:
                _require_private_network()
                ray.init(num_cpus=workers, include_dashboard=False, _node_ip_address="127.0.0.1",
                         log_to_driver=False, runtime_env=runtime_env, configure_logging=False)
        if address:
            self.capacity = max(1, int(ray.cluster_resources().get("CPU", workers)))
        self.remote = ray.remote(num_cpus=1, max_retries=0)(_ray_call)
        if self.started and not address:
            self._audit_listeners()

    def _audit_listeners(self) -> None:
        """Refuse a local instance any of whose sockets a host other than this one could reach."""
        from jppd_core.errors import UserError
        from jppd_core.net_isolation import exposed_listeners, process_tree

        self.ray.get(self.remote.remote(int, 0))  # a worker exists, so its sockets are counted too
        exposed = exposed_listeners(process_tree(os.getpid()))
        if exposed:
            self.shutdown()
            raise UserError([f"--executor ray: the local Ray instance listens beyond loopback: "
                             f"{'; '.join(exposed[:3])}{f' and {len(exposed) - 3} more' if len(exposed) > 3 else ''}; "
                             f"refusing to run"])

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        # a twin shared by several method jobs goes to the object store once (Ray passes the
        # value of a top-level ObjectRef argument to the task)
        return self.remote.remote(fn, *(self._put(a) if isinstance(a, dict) else a for a in args))

    def _put(self, value: dict) -> Any:
        key = id(value)
        hit = self._refs.get(key)
        if hit is None or hit[0] is not value:
            hit = (value, self.ray.put(value))
            self._refs[key] = hit
            while len(self._refs) > 64:
                self._refs.pop(next(iter(self._refs)))
        return hit[1]

    def wait_any(self, handles: list[Any]) -> list[Any]:
        done, _ = self.ray.wait(list(handles), num_returns=1)
        return list(done)

    def done_now(self, handles: list[Any]) -> list[Any]:
        if not handles:
            return []
        done, _ = self.ray.wait(list(handles), num_returns=len(handles), timeout=0)
        return list(done)

    def result(self, handle: Any) -> Any:
        return self.ray.get(handle)

    def shutdown(self) -> None:
        if self.started:
            self.ray.shutdown()


def _require_private_network() -> None:
    """A local Ray instance starts only where loopback is the one interface up (its services bind
    every interface): ``jppd bench`` re-executes itself in such a namespace first."""
    from jppd_core.errors import UserError
    from jppd_core.net_isolation import interfaces_up, loopback_only

    if not loopback_only():
        others = sorted(n for n, lo in interfaces_up().items() if not lo)
        raise UserError([f"--executor ray: a local Ray instance binds its services to every interface and "
                         f"this process sees {', '.join(others)}; start it through `jppd bench --executor ray` "
                         f"(which runs in a private network namespace) or give --ray-address"])


def make_executor(kind: str, workers: int, ray_address: str | None = None) -> Any:
    """``local`` (process pool; serial with one worker) or ``ray``."""
    if kind == "ray":
        return RayExecutor(workers, ray_address)
    if kind != "local":
        from jppd_core.errors import UserError

        raise UserError([f"--executor: found {kind!r}; expected local or ray"])
    return SerialExecutor() if workers <= 1 else ProcessExecutor(workers)
