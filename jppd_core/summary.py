"""Suite summaries over per-episode metric dicts (EVALUATION.md "Suite summaries"; docs/metrics.md).

One method, one list of episodes: counts and rates, means with their counts, rates per 100
episodes, the 5th percentile of the minimum clearance, filter and fallback totals. Paired
comparisons between methods live elsewhere.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

OUTCOME_KEYS: tuple[str, ...] = ("success", "collision", "timeout")
# per-episode values averaged over the episodes where they are not None
CONTINUOUS_KEYS: tuple[str, ...] = (
    "time_to_goal_s", "path_efficiency", "min_clearance_m", "min_static_clearance_m",
    "blockage_s", "induced_deviation_m", "travelled_m", "duration_s",
    "pred_min_ade_m", "pred_min_fde_m", "pred_mean_ade_m", "pred_mean_fde_m",
    "tracker_pos_rmse_m", "tracker_vel_rmse_m_s", "tracker_latency_s", "tracker_missed_share",
    "tracker_false_tracks_per_cycle",
)
# per-episode counts summed over the suite
TOTAL_KEYS: tuple[str, ...] = (
    "near_misses", "hard_brakes", "filter_interventions", "filter_infeasible", "filter_brakes",
    "fallbacks_total", "induced_deviation_count", "steps", "tracker_id_switches",
)
PER_100_KEYS: tuple[str, ...] = ("near_misses", "hard_brakes")
# identity fields of a flagged episode, as far as the record has them (jppd bench adds method/family)
FLAG_ID_KEYS: tuple[str, ...] = ("method", "family", "seed", "episode", "episode_seed")
MAX_FLAGGED_LISTED = 20


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Summarise one method's episodes.

    Args:
        episodes: per-episode dicts from ``metrics.episode_metrics`` (a missing key counts as None).
    Returns:
        A flat, JSON-serialisable dict (keys in docs/metrics.md): ``n_episodes``; for each outcome
        ``<k>_count``, ``<k>_rate`` [%] and ``<k>_rate_upper95`` [%] (``min(100, 300 / N)`` when
        the count is 0, else None); ``robot_at_fault_count``; for each continuous metric
        ``<k>_mean``, ``<k>_std`` (sample, ddof = 1; None below 2 values) and ``<k>_n``;
        ``<k>_total`` for counts (``fallbacks_total`` keeps its name), ``near_misses_per_100``
        and ``hard_brakes_per_100``;
        ``p5_min_clearance_m`` and ``p5_min_clearance_n``; ``fallbacks`` (kind -> total); the
        flags of ``_flags`` (episodes with dropped participants or a planner that never planned).
        Rates and means are None when there is nothing to average.
    """
    n = len(episodes)
    out: dict[str, Any] = {"n_episodes": n}
    for key in OUTCOME_KEYS:
        count = sum(1 for e in episodes if e.get(key) is True)
        out[f"{key}_count"] = count
        out[f"{key}_rate"] = 100.0 * count / n if n else None
        out[f"{key}_rate_upper95"] = min(100.0, 300.0 / n) if n and count == 0 else None
    out["robot_at_fault_count"] = sum(1 for e in episodes if e.get("robot_at_fault") is True)
    for key in CONTINUOUS_KEYS:
        values = _values(episodes, key)
        out[f"{key}_mean"] = float(np.mean(values)) if values.size else None
        out[f"{key}_std"] = float(np.std(values, ddof=1)) if values.size >= 2 else None
        out[f"{key}_n"] = int(values.size)
    for key in TOTAL_KEYS:
        out[_total_key(key)] = int(sum(int(e.get(key) or 0) for e in episodes))
    for key in PER_100_KEYS:
        out[f"{key}_per_100"] = 100.0 * out[f"{key}_total"] / n if n else None
    clear = _values(episodes, "min_clearance_m")
    out["p5_min_clearance_m"] = float(np.percentile(clear, 5)) if clear.size else None
    out["p5_min_clearance_n"] = int(clear.size)
    fallbacks: dict[str, int] = {}
    for e in episodes:
        for kind, count in (e.get("fallbacks") or {}).items():
            fallbacks[str(kind)] = fallbacks.get(str(kind), 0) + int(count)
    out["fallbacks"] = dict(sorted(fallbacks.items()))
    out.update(_flags(episodes))
    return out


def episode_flags(e: dict[str, Any]) -> list[str]:
    """Why an episode's result is not what it seems (empty when it is): participants a stage left
    out (``dropped_agents``), or a planner that never planned (fell back every cycle: a broken
    planner otherwise ends as a plain timeout)."""
    why = [f"{stage} dropped {int(n)} participant-cycle(s) (up to {int((e.get('dropped_agents_max') or {}).get(stage, 0))} "
           f"at once)" for stage, n in sorted((e.get("dropped_agents") or {}).items()) if int(n or 0) > 0]
    steps, fell = int(e.get("steps") or 0), int(e.get("planner_fallback_cycles") or 0)
    if steps > 0 and fell >= steps:
        why.append(f"the planner fell back on every one of its {steps} cycles")
    return why


def _flags(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """``dropped_agents_episodes``, ``dropped_agents_by_stage`` (stage -> participant-cycles),
    ``planner_always_fell_back_episodes``, ``flagged_count`` and ``flagged_episodes`` (the first
    ``MAX_FLAGGED_LISTED``: identity and why)."""
    by_stage: dict[str, int] = {}
    dropped = always = 0
    flagged: list[dict[str, Any]] = []
    for e in episodes:
        stages = {str(k): int(v or 0) for k, v in (e.get("dropped_agents") or {}).items()}
        for k, v in stages.items():
            by_stage[k] = by_stage.get(k, 0) + v
        dropped += any(v > 0 for v in stages.values())
        why = episode_flags(e)
        always += any(w.startswith("the planner fell back") for w in why)
        if why:
            flagged.append({**{k: e[k] for k in FLAG_ID_KEYS if k in e}, "why": why})
    return {"dropped_agents_episodes": dropped, "dropped_agents_by_stage": dict(sorted(by_stage.items())),
            "planner_always_fell_back_episodes": always, "flagged_count": len(flagged),
            "flagged_episodes": flagged[:MAX_FLAGGED_LISTED]}


def format_flags(summary: dict[str, Any], indent: str = "") -> list[str]:
    """Warning lines for ``summarize``'s flagged episodes (none when nothing is flagged)."""
    count = int(summary.get("flagged_count") or 0)
    if not count:
        return []
    lines = [f"{indent}warning: {count} of {summary.get('n_episodes', 0)} episode(s) flagged "
             f"({summary.get('dropped_agents_episodes', 0)} with dropped participants, "
             f"{summary.get('planner_always_fell_back_episodes', 0)} where the planner fell back every cycle):"]
    for f in summary.get("flagged_episodes") or []:
        ident = " ".join(f"{k} {f[k]}" for k in FLAG_ID_KEYS if k in f)
        lines.append(f"{indent}  {ident}: {'; '.join(f['why'])}")
    if count > len(summary.get("flagged_episodes") or []):
        lines.append(f"{indent}  ... and {count - len(summary['flagged_episodes'])} more (episodes.jsonl: "
                     f"dropped_agents, planner_fallback_cycles)")
    return lines


def format_summary_table(summary: dict[str, Any]) -> str:
    """A plain two-column text table of ``summarize``'s output, for the terminal."""
    n = summary.get("n_episodes", 0)
    rows: list[tuple[str, str]] = [("episodes", str(n))]
    for key in OUTCOME_KEYS:
        count, rate = summary.get(f"{key}_count", 0), summary.get(f"{key}_rate")
        text = "n/a" if rate is None else f"{rate:.1f} % ({count}/{n})"
        upper = summary.get(f"{key}_rate_upper95")
        if upper is not None:
            text += f", none in {n}: 95 % upper bound {upper:.1f} %"
        rows.append((f"{key} rate", text))
    rows.append(("robot-at-fault collisions", str(summary.get("robot_at_fault_count", 0))))
    for key in CONTINUOUS_KEYS:
        mean, std, count = summary.get(f"{key}_mean"), summary.get(f"{key}_std"), summary.get(f"{key}_n", 0)
        if mean is None:
            text = "n/a"
        else:
            text = f"{_num(mean)} +/- {_num(std)} (n={count})" if std is not None else f"{_num(mean)} (n={count})"
        rows.append((key, text))
    rows.append(("p5_min_clearance_m", _num(summary.get("p5_min_clearance_m"))))
    for key in PER_100_KEYS:
        rows.append((f"{key} per 100 episodes", f"{_num(summary.get(f'{key}_per_100'))} "
                     f"(total {summary.get(f'{key}_total', 0)})"))
    for key in ("filter_interventions", "filter_infeasible", "filter_brakes", "fallbacks_total"):
        rows.append((f"{_total_key(key)}", str(summary.get(_total_key(key), 0))))
    fallbacks = summary.get("fallbacks") or {}
    if fallbacks:
        rows.append(("fallbacks by kind", ", ".join(f"{k}: {v}" for k, v in fallbacks.items())))
    rows.append(("episodes with dropped participants", str(summary.get("dropped_agents_episodes", 0))))
    rows.append(("episodes the planner fell back every cycle", str(summary.get("planner_always_fell_back_episodes", 0))))
    width = max(len(label) for label, _ in rows)
    lines = [f"{'metric'.ljust(width)}  value", f"{'-' * width}  {'-' * 5}"]
    lines += [f"{label.ljust(width)}  {value}" for label, value in rows]
    lines += format_flags(summary)
    return "\n".join(lines)


def _total_key(key: str) -> str:
    """Summary key of a summed count: ``<k>_total`` (``fallbacks_total`` stays as it is)."""
    return key if key.endswith("_total") else f"{key}_total"


def _values(episodes: list[dict[str, Any]], key: str) -> np.ndarray:
    vals = [e.get(key) for e in episodes]
    x = np.array([float(v) for v in vals if v is not None and not isinstance(v, bool)], dtype=np.float64)
    return x[np.isfinite(x)]


def _num(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:.3f}"
