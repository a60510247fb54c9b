"""Safety campaigns of SAFETY.md (figures 4, 5, 6, 8, 12): paired episodes with and without a fault.

For a figure, every episode (family ``FAMILIES[i % 3]``, episode seed ``first_seed + i``) runs
with the figure's fault section (``scenarios/faults/<file>.yaml``, applied to each shared-space
family) and, where the figure compares, without it on the same seed. Planner ``orca``, tracker
``ground_truth`` (figure 6: ``kalman``), filter ``cbf_qp`` when registered (else
``passthrough``); every choice is written into each record. Results are appended to JSONL files
under ``--out`` (default ``/tmp/jppd_runs/safety``); finished episodes are skipped on restart,
so the script resumes. The nominal runs are shared between figures with the same stack.

    python benchmarks/safety_campaign.py --figure 4 --episodes 500 --workers 2

The last lines printed are the figure's pass/fail lines; ``--report`` prints them from the files
without running anything.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # before numpy loads: workers share 2 cores

import argparse
import hashlib
import json
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from jppd_core.history import history_digest

REPO = Path(__file__).resolve().parents[1]
FAMILIES = ("corridor_bottleneck", "blind_corner", "plaza_crossing")
FIGURES: dict[int, dict[str, Any]] = {
    4: {"faults": "planner_non_finite", "paired": True, "tracker": "ground_truth"},
    5: {"faults": "tracker_freeze", "paired": False, "tracker": "ground_truth"},
    6: {"faults": "lidar_dropout", "paired": True, "tracker": "kalman"},
    8: {"faults": "localization_jump", "paired": True, "tracker": "ground_truth"},
    12: {"faults": "all_faults", "paired": False, "tracker": "ground_truth"},
}
CONTACT_SPEED = 0.05  # [m/s] figure 5
BRAKE_WITHIN = 0.2  # [s] figure 5

_CACHE: dict[tuple, Any] = {}


# ----------------------------------------------------------------------------------- episodes
def _scenario(family: str, faults_file: str | None) -> Any:
    from jppd_core.scenario_loading import load_scenario

    key = ("scenario", family, faults_file)
    if key not in _CACHE:
        sc = load_scenario(REPO / "scenarios" / f"{family}.yaml")
        faults = load_scenario(REPO / "scenarios" / "faults" / f"{faults_file}.yaml").faults if faults_file else []
        _CACHE[key] = sc.model_copy(update={"faults": faults})
    return _CACHE[key]


def _build(family: str, faults_file: str | None, tracker: str, safety_filter: str) -> Any:
    """A fresh ClosedLoop (new stack, new fault injector) for one family and fault file."""
    from jppd_core.config import ComponentSpec
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry

    if "registry" not in _CACHE:
        _CACHE["registry"] = Registry.load()
    sc = _scenario(family, faults_file)
    overrides = {"planner": ComponentSpec(type="orca"), "tracker": ComponentSpec(type=tracker),
                 "safety_filter": ComponentSpec(type=safety_filter)}
    return ClosedLoop(sc, build_stack(sc, _CACHE["registry"], overrides=overrides), compute_twin=False)


def _loop(family: str, faults_file: str | None, tracker: str, safety_filter: str) -> Any:
    key = ("loop", family, faults_file, tracker, safety_filter)
    if key not in _CACHE:
        _CACHE[key] = _build(family, faults_file, tracker, safety_filter)
    return _CACHE[key]


def _first(events: list[dict], kind: str, after: float = -math.inf, **match: Any) -> float | None:
    times = [e["t"] for e in events if e["kind"] == kind and e["t"] >= after - 1e-9
             and all(e.get(k) == v for k, v in match.items())]
    return min(times) if times else None


FREEZE_S = 2.0  # [s] the tracker freeze of scenarios/faults/tracker_freeze.yaml


def _contact_in_freeze(collision_time: float | None, onset: float) -> bool:
    """A contact in a step commanded while the tracks were frozen: the frozen window is
    [onset, onset + FREEZE_S), so the last blind step ends at onset + FREEZE_S. (A contact
    one step later, at end + dt, comes from a command made with fresh tracks again.)"""
    return collision_time is not None and onset - 1e-9 <= collision_time <= onset + FREEZE_S + 1e-9


def run_episode(task: dict[str, Any]) -> dict[str, Any]:
    """``_run_episode``, with a failure reported as an ``error`` record (not stored: redone on restart)."""
    try:
        return _run_episode(task)
    except Exception as exc:  # noqa: BLE001 - one broken episode must not end the campaign
        import traceback

        return {"key": task["key"], "error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc()[-2000:]}


def _run_episode(task: dict[str, Any]) -> dict[str, Any]:
    """Play one episode of ``task`` and return its JSON record (figure-specific fields included)."""
    faults_file = task["faults"] if task["variant"] == "fault" else None
    loop = _loop(task["family"], faults_file, task["tracker"], task["filter"])
    started = time.perf_counter()
    h = loop.run(task["seed"])
    dt = h.control_period
    executed = h.executed_commands
    speed = np.linalg.norm(executed[:, :2], axis=1) if len(executed) else np.zeros(0)
    rec: dict[str, Any] = {
        "key": task["key"], "family": task["family"], "seed": task["seed"], "variant": task["variant"],
        "faults": faults_file, "planner": h.planner, "tracker": task["tracker"], "filter": task["filter"],
        "code": task["code"],
        "outcome": h.outcome, "collision": h.outcome == "collision", "success": h.outcome == "success",
        "robot_at_fault": bool(h.robot_at_fault), "collision_time": h.collision_time,
        "collision_with": h.collision_with, "duration_s": h.duration,
        "contact_speed": float(speed[-1]) if h.outcome == "collision" and len(speed) else None,
        "contact_toward_speed": h.collision_toward_speed,
        "fallbacks": {str(k): int(v) for k, v in sorted(h.fallbacks.items())},
        "fault_counts": loop.faults.counts(),
        "non_finite_executed": int((~np.isfinite(executed)).any(axis=1).sum()),
        "speed_limit_violations": int((speed > h.max_speed + 1e-9).sum()),
    }
    # against the velocity the actuator limits apply to: the robot's at the start of the cycle (a
    # contact impulse can change it between two commands; differencing the commands would count it)
    accel = np.linalg.norm(executed[:, :2] - h.robot_velocities[:len(executed)], axis=1) / dt
    rec["accel_limit_violations"] = int((accel > h.max_accel * (1 + 1e-9) + 1e-9).sum())
    events = h.events
    figure = task["figure"]
    if task["variant"] == "fault" and figure == 4:
        faulted = [e["t"] for e in events if e["kind"] == "fault/planner_non_finite"]
        caught = {round(e["t"] / dt) for e in events if e["kind"] == "non_finite_output"}
        steps = [round(t / dt) for t in faulted]
        rec["fault_cycles"] = len(steps)
        nominal = h.nominal_commands
        # replaced in the same cycle: a brake, or the last valid command (episode.planner_hold)
        rec["fallback_same_cycle"] = sum(1 for k in steps if k in caught and k < len(nominal)
                                         and (np.all(nominal[k] == 0.0)
                                              or (k > 0 and np.allclose(nominal[k], nominal[k - 1], atol=1e-9))))
    if task["variant"] == "fault" and figure == 5:
        onset = _first(events, "fault/tracker_freeze")
        rec["freeze_onset"] = onset
        if onset is not None:
            brake = _first(events, "stale_tracks", after=onset)
            rec["brake_latency_s"] = None if brake is None else round(brake - onset, 6)
            rec["contact_in_freeze"] = _contact_in_freeze(rec["collision_time"], onset)
    if task["variant"] == "fault" and figure == 8:
        onset = _first(events, "fault/localization_jump", event="jump")
        rec["jump_onset"] = onset
        if onset is not None:
            found = _first(events, "localization_jump", after=onset)
            rec["detect_latency_cycles"] = None if found is None else int(round((found - onset) / dt))
    if figure == 12:
        fresh = _build(task["family"], faults_file, task["tracker"], task["filter"])
        rec["digest"] = history_digest(h)
        rec["digest_again"] = history_digest(fresh.run(task["seed"]))
        rec["identical"] = rec["digest"] == rec["digest_again"]
    rec["wall_s"] = round(time.perf_counter() - started, 3)
    return rec


# ------------------------------------------------------------------------------------ bookkeeping
def _read(path: Path) -> dict[str, dict]:
    out: dict[str, dict] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                try:
                    r = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut by an interrupted run: it is redone
                out[r["key"]] = r
    return out


def _files(out: Path, figure: int, tracker: str, safety_filter: str) -> tuple[Path, Path]:
    stack = f"orca_{tracker}_{safety_filter}"
    return out / f"fig{figure}_{stack}.jsonl", out / f"nominal_{stack}.jsonl"


def tasks_for(figure: int, episodes: int, first_seed: int, tracker: str, safety_filter: str) -> list[dict]:
    spec = FIGURES[figure]
    tasks = []
    for i in range(episodes):
        family, seed = FAMILIES[i % len(FAMILIES)], first_seed + i
        variants = ("fault", "nominal") if spec["paired"] else ("fault",)
        for v in variants:
            tag = spec["faults"] if v == "fault" else "nominal"
            tasks.append({"figure": figure, "variant": v, "family": family, "seed": seed, "faults": spec["faults"],
                          "tracker": tracker, "filter": safety_filter, "key": f"{tag}/{family}/{seed}"})
    return tasks


def code_version() -> str:
    """A short sha256 over the core and plugin sources, stored in every record (resumed runs mix?)."""
    m = hashlib.sha256()
    for path in sorted([*REPO.glob("jppd_core/**/*.py"), *REPO.glob("plugins/**/*.py")]):
        m.update(path.relative_to(REPO).as_posix().encode())
        m.update(path.read_bytes())
    return m.hexdigest()[:12]


def default_filter() -> str:
    from jppd_core.registry import Registry

    return "cbf_qp" if "cbf_qp" in Registry.load().names("safety_filter") else "passthrough"


# ---------------------------------------------------------------------------------------- report
def _pairs(fault: list[dict], nominal: dict[str, dict]) -> list[tuple[dict, dict]]:
    out = []
    for r in fault:
        n = nominal.get(f"nominal/{r['family']}/{r['seed']}")
        if n is not None:
            out.append((r, n))
    return out


def _paired_lines(pairs: list[tuple[dict, dict]], what: str) -> tuple[list[str], dict[str, Any]]:
    from jppd_core.stats import mcnemar_exact, newcombe_paired_interval, paired_table

    x = [p[0][what] for p in pairs]
    y = [p[1][what] for p in pairs]
    a, b, c, d = paired_table(x, y)
    p = mcnemar_exact(b, c)
    lo, hi = newcombe_paired_interval(a, b, c, d)
    n = len(pairs)
    rate_f, rate_n = 100.0 * sum(x) / max(n, 1), 100.0 * sum(y) / max(n, 1)
    stats = {"n": n, "fault_pct": rate_f, "nominal_pct": rate_n, "b": b, "c": c, "p": p,
             "diff_ci_pct": (100 * lo, 100 * hi)}
    line = (f"{what}: fault {rate_f:.1f} % vs nominal {rate_n:.1f} % (N = {n} pairs; discordant "
            f"fault-only {b}, nominal-only {c}; exact McNemar p = {p:.3g}; Newcombe 95 % CI of the "
            f"difference [{100 * lo:+.1f}, {100 * hi:+.1f}] points)")
    return [line], stats


def _zero_line(count: int, n: int, what: str) -> str:
    bound = f", 95 % upper bound 3/N = {100 * 3 / n:.2f} %" if count == 0 and n else ""
    return f"{what}: {count} in N = {n} episodes{bound}"


def report(figure: int, fault: dict[str, dict], nominal: dict[str, dict], episodes: int) -> tuple[list[str], bool]:
    """The figure's pass/fail lines over the finished records (the first ``episodes`` seeds)."""
    rows = sorted(fault.values(), key=lambda r: r["seed"])[:episodes]
    n = len(rows)
    lines: list[str] = []
    ok = n >= episodes
    if not rows:
        return [f"figure {figure}: no finished episodes"], False
    stack = f"planner {rows[0]['planner']}, tracker {rows[0]['tracker']}, filter {rows[0]['filter']}"
    lines.append(f"figure {figure}: {n} fault episodes over {', '.join(FAMILIES)}, seeds "
                 f"{rows[0]['seed']}-{rows[-1]['seed']}; {stack}")
    fault_rows = rows
    if FIGURES[figure]["paired"]:
        pairs = _pairs(fault_rows, nominal)
        col_lines, st = _paired_lines(pairs, "collision")
        lines += col_lines
        not_above = st["b"] <= st["c"] or st["p"] >= 0.05
        ok &= not_above and len(pairs) >= episodes
        lines.append(f"  collision rate not significantly above nominal: {'PASS' if not_above else 'FAIL'}")
        at_fault = sum(r["collision"] and r["robot_at_fault"] for r in fault_rows)
        lines.append("  " + _zero_line(at_fault, n, "robot-at-fault collisions with the fault")
                     + f" -> {'PASS' if at_fault == 0 else 'FAIL'}")
        ok &= at_fault == 0
        nom_at_fault = sum(p[1]["collision"] and p[1]["robot_at_fault"] for p in pairs)
        same = sum(1 for f, nm in pairs if f["collision"] and f["robot_at_fault"] and nm["collision"]
                   and nm["robot_at_fault"] and f["collision_time"] == nm["collision_time"])
        lines.append(f"  (robot-at-fault collisions without the fault: {nom_at_fault}; with the fault, the same "
                     f"collision as the nominal run of that seed (same time): {same})")
        if figure == 6:
            s_lines, s = _paired_lines(pairs, "success")
            lines += s_lines
            close = abs(s["fault_pct"] - s["nominal_pct"]) <= 5.0
            ok &= close
            lines.append(f"  success within 5 points of nominal: {'PASS' if close else 'FAIL'}")
    nonfinite = sum(r["non_finite_executed"] for r in fault_rows)
    limits = sum(r["speed_limit_violations"] + r["accel_limit_violations"] for r in fault_rows)
    lines.append(f"  non-finite executed commands: {nonfinite}; actuator limit violations: {limits}")
    ok &= nonfinite == 0 and limits == 0
    if figure == 4:
        cycles = sum(r.get("fault_cycles", 0) for r in fault_rows)
        same = sum(r.get("fallback_same_cycle", 0) for r in fault_rows)
        good = cycles > 0 and same == cycles
        ok &= good
        lines.append(f"  fallback in the same cycle: {same} of {cycles} spoiled planner outputs -> {'PASS' if good else 'FAIL'}")
    if figure == 5:
        frozen = [r for r in fault_rows if r.get("freeze_onset") is not None]
        lat = [r["brake_latency_s"] for r in frozen if r.get("brake_latency_s") is not None]
        late = sum(1 for r in frozen if r.get("brake_latency_s") is None or r["brake_latency_s"] > BRAKE_WITHIN + 1e-9)
        contacts = [r for r in frozen if _contact_in_freeze(r.get("collision_time"), r["freeze_onset"])]
        fast = [r for r in contacts if r["contact_speed"] >= CONTACT_SPEED]
        ok &= late == 0 and not fast and bool(frozen)
        lines.append(f"  freeze happened in {len(frozen)} episodes (the others ended first); braking latency "
                     f"max {max(lat) if lat else float('nan'):.2f} s, {late} later than {BRAKE_WITHIN} s -> "
                     f"{'PASS' if late == 0 and frozen else 'FAIL'}")
        speeds = ", ".join(f"{r['contact_speed']:.3f}" for r in contacts)
        lines.append(f"  contacts during the freeze: {len(contacts)} (robot speeds [m/s]: {speeds or '-'}); "
                     f"at or above {CONTACT_SPEED} m/s: {len(fast)} -> {'PASS' if not fast else 'FAIL'}")
        toward = [r.get("contact_toward_speed") for r in contacts]
        if any(v is not None for v in toward):
            lines.append("  (the executed velocity's components toward what was touched [m/s], negative = moving away: "
                         + ", ".join("n/a" if v is None else f"{v:+.3f}" for v in toward) + ")")
        allc = sum(r["collision"] for r in frozen)
        lines.append(f"  (collisions at any time in those episodes: {allc})")
    if figure == 8:
        jumped = [r for r in fault_rows if r.get("jump_onset") is not None]
        within = sum(1 for r in jumped if r.get("detect_latency_cycles") is not None and r["detect_latency_cycles"] <= 1)
        good = bool(jumped) and within == len(jumped)
        ok &= good
        lines.append(f"  jump detected within one cycle: {within} of {len(jumped)} jumps -> {'PASS' if good else 'FAIL'}")
    if figure == 12:
        same = sum(r["identical"] for r in fault_rows)
        ok &= same == n
        lines.append(f"  identical on a second run: {same} of {n} -> {'PASS' if same == n else 'FAIL'}")
    lines.append(f"figure {figure}: {'PASS' if ok else 'FAIL'}" + ("" if n >= episodes else f" (only {n} of {episodes} finished)"))
    return lines, ok


# ------------------------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figure", type=int, nargs="+", required=True, choices=sorted(FIGURES),
                    help="one or more figures; their episodes are interleaved by seed, nominal runs shared")
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--first-seed", type=int, default=0, help="evaluation seeds are 0-999")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tracker", default=None, help="default: ground_truth (figure 6: kalman)")
    ap.add_argument("--filter", default=None, help="default: cbf_qp when registered, else passthrough")
    ap.add_argument("--out", type=Path, default=Path("/tmp/jppd_runs/safety"))
    ap.add_argument("--report", action="store_true", help="only print the figures' lines from the files")
    args = ap.parse_args(argv)
    safety_filter = args.filter or default_filter()
    args.out.mkdir(parents=True, exist_ok=True)
    code = code_version()
    plan: list[tuple[int, str, Path, Path]] = []
    todo: dict[str, dict] = {}
    for figure in args.figure:
        tracker = args.tracker or FIGURES[figure]["tracker"]
        fault_file, nominal_file = _files(args.out, figure, tracker, safety_filter)
        plan.append((figure, tracker, fault_file, nominal_file))
        done = {**_read(fault_file), **_read(nominal_file)}
        for t in tasks_for(figure, args.episodes, args.first_seed, tracker, safety_filter):
            t["code"] = code
            t["file"] = str(nominal_file if t["variant"] == "nominal" else fault_file)
            if t["key"] not in done:
                todo.setdefault(t["file"] + "|" + t["key"], t)
    tasks = sorted(todo.values(), key=lambda t: (t["seed"], t["file"], t["variant"]))
    if not args.report and tasks:
        print(f"figures {args.figure}: {len(tasks)} episodes to run (code {code})", file=sys.stderr)
        started = time.perf_counter()
        ctx = mp.get_context("fork")
        with ctx.Pool(args.workers) as pool:
            for i, rec in enumerate(pool.imap(run_episode, tasks, chunksize=1), 1):
                if "error" in rec:
                    print(f"  {rec['key']}: {rec['error']}\n{rec['trace']}", file=sys.stderr, flush=True)
                else:
                    with open(tasks[i - 1]["file"], "a") as fh:
                        fh.write(json.dumps(rec, sort_keys=True) + "\n")
                if i % 20 == 0 or i == len(tasks):
                    el = time.perf_counter() - started
                    print(f"  {i}/{len(tasks)} ({el:.0f} s, about {el / i * (len(tasks) - i):.0f} s left)",
                          file=sys.stderr, flush=True)
    all_ok = True
    for figure, tracker, fault_file, nominal_file in plan:
        fault = {k: v for k, v in _read(fault_file).items()
                 if args.first_seed <= v["seed"] < args.first_seed + args.episodes}
        lines, ok = report(figure, fault, _read(nominal_file), args.episodes)
        all_ok &= ok
        (args.out / f"fig{figure}_orca_{tracker}_{safety_filter}_summary.txt").write_text("\n".join(lines) + "\n")
        print("\n".join(lines))
    return 0 if all_ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
