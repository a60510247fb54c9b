"""Bench summaries: per-family tables, across-seed spread, paired comparisons, latency.

``summary.json`` holds only deterministic numbers (same episodes -> same file); wall-clock figures
go to ``timings_summary.json`` and to a separate, labelled section of ``summary.md``.

Paired comparisons of each method against the reference use the episodes both completed (same
family, seed, episode): success and collision by an exact McNemar test with a Newcombe (method 10)
95 % interval of the difference in percentage points; continuous metrics by a seeded percentile
bootstrap of the mean paired difference (episodes where either value is undefined dropped).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from jppd_core import stats
from jppd_core.bench_exec import histogram_quantile
from jppd_core.summary import summarize

BINARY = ("success", "collision")
RATES = ("success", "collision", "timeout")
# (record key, label, unit) of the continuous metrics compared in pairs
PAIRED_CONTINUOUS: tuple[tuple[str, str, str], ...] = (
    ("min_clearance_m", "min clearance", "m"),
    ("time_to_goal_s", "time to goal", "s"),
    ("path_efficiency", "path efficiency", ""),
    ("blockage_s", "blockage", "s"),
    ("induced_deviation_m", "induced deviation", "m"),
    ("near_misses", "near misses", "/ep"),
    ("hard_brakes", "hard brakes", "/ep"),
)
ACROSS_SEEDS = ("success_rate", "collision_rate", "timeout_rate", "min_clearance_m_mean",
                "time_to_goal_s_mean", "path_efficiency_mean", "near_misses_per_100", "hard_brakes_per_100",
                "p5_min_clearance_m")
POOLED = "all families"


def _f(x: Any) -> float:
    return math.nan if x is None or isinstance(x, bool) else float(x)


def _clean(x: Any) -> Any:
    """JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def paired_comparison(recs: list[dict], refs: list[dict], n_boot: int, seed: int = 0) -> dict[str, Any]:
    """Paired differences of ``recs`` (a method) against ``refs`` (the reference), matched by
    (family, seed, episode).

    Returns:
        ``{"n_pairs", "<binary>": {table, diff_pp, lo_pp, hi_pp, mcnemar_p}, "<continuous>":
        {mean_diff, lo, hi, n}}``.
    """
    ref_by = {(r["family"], r["seed"], r["episode"]): r for r in refs}
    pairs = [(r, ref_by[(r["family"], r["seed"], r["episode"])]) for r in recs
             if (r["family"], r["seed"], r["episode"]) in ref_by]
    out: dict[str, Any] = {"n_pairs": len(pairs)}
    for key in BINARY:
        x = [bool(a.get(key)) for a, _ in pairs]
        y = [bool(b.get(key)) for _, b in pairs]
        a, b, c, d = stats.paired_table(x, y) if pairs else (0, 0, 0, 0)
        n = a + b + c + d
        lo, hi = stats.newcombe_paired_interval(a, b, c, d)
        out[key] = {"table": [a, b, c, d], "diff_pp": 100.0 * (b - c) / n if n else None,
                    "lo_pp": 100.0 * lo if n else None, "hi_pp": 100.0 * hi if n else None,
                    "mcnemar_p": stats.mcnemar_exact(b, c)}
    for key, _, _ in PAIRED_CONTINUOUS:
        x = np.array([_f(a.get(key)) for a, _ in pairs])
        y = np.array([_f(b.get(key)) for _, b in pairs])
        m, lo, hi = stats.paired_bootstrap_interval(x, y, n_boot=n_boot, seed=seed) if pairs else (math.nan,) * 3
        out[key] = {"mean_diff": m, "lo": lo, "hi": hi, "n": int(np.sum(np.isfinite(x) & np.isfinite(y)))}
    return out


def _across_seeds(recs: list[dict]) -> dict[str, Any]:
    seeds = sorted({r["seed"] for r in recs})
    per = [summarize([r for r in recs if r["seed"] == s]) for s in seeds]
    out = {}
    for key in ACROSS_SEEDS:
        m, sd = stats.mean_std([_f(p.get(key)) for p in per])
        out[key] = {"mean": m, "std": sd, "n_seeds": len(seeds)}
    return out


def build_summary(plan: Any, records: list[dict], n_boot: int = 2000) -> dict[str, Any]:
    """The deterministic summary of a bench directory's records (see module docstring)."""
    labels = [f.label for f in plan.suite.families]
    sweep = {f.label: {"key": f.sweep_key, "value": f.sweep_value} for f in plan.suite.families if f.sweep_key}
    groups: list[tuple[str, list[str]]] = [(lab, [lab]) for lab in labels]
    named: dict[str, list[str]] = {}
    for f in plan.suite.families:
        if f.group:
            named.setdefault(f.group, []).append(f.label)
    groups += [(f"pooled: {g}", members) for g, members in named.items()
               if len(members) > 1 and len(members) < len(labels)]
    if len(labels) > 1:
        groups.append((POOLED, labels))
    fams: dict[str, Any] = {}
    for name, members in groups:
        entry: dict[str, Any] = {"members": members, "methods": {}}
        if name in sweep:
            entry["sweep"] = sweep[name]
        ref_recs = [r for r in records if r["method"] == plan.reference and r["family"] in members]
        for m in plan.methods:
            recs = [r for r in records if r["method"] == m and r["family"] in members]
            e: dict[str, Any] = {"n_episodes": len(recs), "summary": summarize(recs),
                                 "across_seeds": _across_seeds(recs) if recs else {}}
            if m != plan.reference and recs and ref_recs:
                e["paired_vs_reference"] = paired_comparison(recs, ref_recs, n_boot)
            entry["methods"][m] = e
        fams[name] = entry
    complete = {lab: {m: sum(1 for r in records if r["method"] == m and r["family"] == lab) for m in plan.methods}
                for lab in labels}
    planned = len(plan.seeds) * plan.episodes
    # the variants' specs as their records carry them (so a summary rebuilt from committed records,
    # which know no specs of their own, says the same); absent when no method is a variant
    variants = {r["method"]: r["variant"] for r in records if "variant" in r and r["method"] in plan.methods}
    return _clean({
        **({"variants": {m: variants[m] for m in plan.methods if m in variants}} if variants else {}),
        "suite": plan.suite.name, "suite_file": plan.suite.path, "protocol": plan.protocol,
        "seeds": list(plan.seeds), "episodes_per_seed": plan.episodes, "planned_per_family": planned,
        "methods": plan.methods, "reference": plan.reference, "n_boot": n_boot,
        "completed": complete, "family_order": [name for name, _ in groups], "complete": all(v == planned for d in complete.values() for v in d.values()),
        "families": fams,
    })


def build_timings(plan: Any, timings: list[dict]) -> dict[str, Any]:
    """Latency median/p95 per stage and method (all cycles pooled, ~1 % histogram resolution) and
    wall-clock seconds per episode; not deterministic."""
    out: dict[str, Any] = {}
    for m in plan.methods:
        rows = [t for t in timings if t["method"] == m]
        merged: dict[str, dict[str, int]] = {}
        for t in rows:
            for stage, h in (t.get("hist") or {}).items():
                acc = merged.setdefault(stage, {})
                for b, c in h.items():
                    acc[b] = acc.get(b, 0) + int(c)
        walls = np.array([float(t["wall_s"]) for t in rows]) if rows else np.zeros(0)
        steps = np.array([float(t.get("steps", 0)) for t in rows]) if rows else np.zeros(0)
        out[m] = {
            "episodes": len(rows),
            "wall_s_per_episode_mean": float(walls.mean()) if walls.size else None,
            "wall_s_per_episode_median": float(np.median(walls)) if walls.size else None,
            "wall_ms_per_step": float(walls.sum() / steps.sum() * 1e3) if steps.sum() > 0 else None,
            "stages": {s: {"median_ms": histogram_quantile(h, 0.5), "p95_ms": histogram_quantile(h, 0.95),
                           "n": int(sum(h.values()))} for s, h in sorted(merged.items())},
        }
    return _clean(out)


# --------------------------------------------------------------------------------- markdown
def _pct(count: int, n: int, upper: float | None) -> str:
    if not n:
        return "n/a"
    text = f"{100.0 * count / n:.1f} ({count}/{n})"
    if count == 0 and upper is not None:
        text += f", <= {upper:.1f}"
    return text


def _num(x: Any, nd: int = 2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _pm(across: dict, key: str, pooled: Any, nd: int) -> str:
    a = across.get(key) or {}
    if a.get("n_seeds", 0) >= 2 and a.get("std") is not None:
        return f"{_num(a.get('mean'), nd)} +/- {_num(a.get('std'), nd)}"
    return _num(pooled, nd)


def _ci(d: dict, key: str, nd: int, scale: float = 1.0) -> str:
    m, lo, hi = d.get(key[0]), d.get(key[1]), d.get(key[2])
    if m is None:
        return "n/a"
    return f"{m * scale:+.{nd}f} [{_num(lo * scale if lo is not None else None, nd)}, " \
           f"{_num(hi * scale if hi is not None else None, nd)}]"


def _sig(x: Any) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def _p(p: Any) -> str:
    return "n/a" if p is None else (f"{p:.3f}" if p >= 0.001 else "<0.001")


def variant_text(spec: dict[str, Any]) -> str:
    """A variant's spec in words: ``planner `jppd` with {"steps": 5}, filter `cbf_qp```."""
    def part(kind: str, name: str, params: dict | None) -> str:
        return f"{kind} `{name}`" + (f" with `{json.dumps(params, sort_keys=True)}`" if params else "")

    parts = [part("planner", spec["planner"], spec.get("params"))]
    for kind in ("filter", "tracker"):
        if spec.get(kind):
            parts.append(part(kind, spec[kind], spec.get(f"{kind}_params")))
    return ", ".join(parts)


def format_markdown(summary: dict[str, Any], timings: dict[str, Any] | None = None,
                    families: list[str] | None = None, title: str | None = None, level: int = 1) -> str:
    """``summary.md``: per family a results table and a paired table; then latency (wall-clock).

    Args:
        summary: from ``build_summary``.
        timings: from ``build_timings`` (None: no latency section).
        families: only these family (or pooled) entries, in this order (default: all).
        title: heading (default ``Bench `SUITE```); ``level`` its markdown level.
    """
    h = "#" * level
    heading = title or f"Bench `{summary['suite']}`"
    lines = [f"{h} {heading}", ""]
    planned = summary["planned_per_family"]
    lines.append(f"Protocol: seeds {summary['seeds']} x {summary['episodes_per_seed']} episodes per family "
                 f"({planned} per family per method); reference method `{summary['reference']}`.")
    for m, v in (summary.get("variants") or {}).items():
        lines.append(f"Variant `{m}`: {variant_text(v)}.")
    if not summary["complete"]:
        done = sorted({v for d in summary["completed"].values() for v in d.values()})
        lines.append(f"**Incomplete run**: finished episodes per family and method range over {done} of "
                     f"{planned}; the tables below cover only what finished.")
    lines += ["", "Rates in %, with the count; where a count is 0 the 95 % upper bound 3/N is given "
              "(`<= x`). With 2 or more seeds, values are mean +/- std across seeds. Paired differences "
              "are method minus reference over the episodes both finished: success/collision in "
              "percentage points with a Newcombe 95 % interval and the exact McNemar p; continuous "
              f"metrics as mean difference with a percentile bootstrap 95 % interval "
              f"({summary['n_boot']} resamples, seed 0).", ""]
    chosen = families if families is not None else summary.get("family_order", list(summary["families"]))
    for name in chosen:
        fam = summary["families"][name]
        head = name if len(fam["members"]) == 1 else f"{name} ({', '.join(fam['members'])})"
        lines += [f"{h}# {head}", ""]
        lines.append("| method | episodes | success % | collision % | timeout % | min clearance [m] | "
                     "P5 d_min [m] | time to goal [s] | path eff. | near misses /100 | hard brakes /100 |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for m in summary["methods"]:
            e = fam["methods"][m]
            s, a = e["summary"], e["across_seeds"]
            n = s["n_episodes"]
            cells = [f"`{m}`", str(n)]
            for k in RATES:
                if a.get(f"{k}_rate", {}).get("n_seeds", 0) >= 2:
                    upper = s.get(f"{k}_rate_upper95")
                    bound = f", <= {upper:.1f}" if s[f"{k}_count"] == 0 and upper is not None else ""
                    cells.append(_pm(a, f"{k}_rate", None, 1) + f" ({s[f'{k}_count']}/{n}{bound})")
                else:
                    cells.append(_pct(s[f"{k}_count"], n, s.get(f"{k}_rate_upper95")))
            cells += [_pm(a, "min_clearance_m_mean", s.get("min_clearance_m_mean"), 3),
                      _pm(a, "p5_min_clearance_m", s.get("p5_min_clearance_m"), 3),
                      _pm(a, "time_to_goal_s_mean", s.get("time_to_goal_s_mean"), 1),
                      _pm(a, "path_efficiency_mean", s.get("path_efficiency_mean"), 3),
                      _pm(a, "near_misses_per_100", s.get("near_misses_per_100"), 1),
                      _pm(a, "hard_brakes_per_100", s.get("hard_brakes_per_100"), 1)]
            lines.append("| " + " | ".join(cells) + " |")
        paired = {m: fam["methods"][m]["paired_vs_reference"] for m in summary["methods"]
                  if "paired_vs_reference" in fam["methods"][m]}
        if paired:
            lines += ["", f"Paired against `{summary['reference']}`:", ""]
            lines.append("| method | pairs | d success [pp] | McNemar p | d collision [pp] | McNemar p | "
                         "d min clearance [m] | d time to goal [s] | d path eff. | d near misses /ep |")
            lines.append("|---|---|---|---|---|---|---|---|---|---|")
            for m, d in paired.items():
                cells = [f"`{m}`", str(d["n_pairs"])]
                for k in BINARY:
                    cells += [_ci(d[k], ("diff_pp", "lo_pp", "hi_pp"), 1), _p(d[k]["mcnemar_p"])]
                cells += [_ci(d["min_clearance_m"], ("mean_diff", "lo", "hi"), 3),
                          _ci(d["time_to_goal_s"], ("mean_diff", "lo", "hi"), 2)
                          + f" (n={d['time_to_goal_s']['n']})",
                          _ci(d["path_efficiency"], ("mean_diff", "lo", "hi"), 3),
                          _ci(d["near_misses"], ("mean_diff", "lo", "hi"), 2)]
                lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    if timings:
        lines += [f"{h}# Latency (wall-clock; varies between runs, not part of the deterministic results)", "",
                  "Median / p95 per control cycle in ms over all recorded cycles (about 1 % bin "
                  "resolution), one BLAS/torch thread per worker; and wall-clock seconds per episode.", ""]
        stages = sorted({s for t in timings.values() for s in t["stages"]})
        lines.append("| method | episodes | s / episode | " + " | ".join(stages) + " |")
        lines.append("|---|---|---|" + "---|" * len(stages))
        for m in [m for m in summary["methods"] if m in timings]:
            t = timings[m]
            cells = [f"`{m}`", str(t["episodes"]), _num(t["wall_s_per_episode_mean"], 2)]
            for st in stages:
                x = t["stages"].get(st)
                cells.append(f"{_sig(x['median_ms'])} / {_sig(x['p95_ms'])}" if x and x["n"] else "n/a")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_report(plan: Any, n_boot: int = 2000, figures: bool = True) -> dict[str, Any]:
    """Write summary.json, summary.md, timings_summary.json (and figures) from ``plan.out``.

    Returns:
        ``{"summary": ..., "timings": ..., "text": a short terminal table}``.
    """
    from jppd_core.bench import _atomic_write, read_jsonl

    out = Path(plan.out)
    wanted = set(plan.methods)
    labels = {f.label for f in plan.suite.families}
    records = [r for r in read_jsonl(out / "episodes.jsonl")
               if r["method"] in wanted and r["family"] in labels and r["seed"] in plan.seeds
               and r["episode"] < plan.episodes]
    timings_rows = [t for t in read_jsonl(out / "timings.jsonl")
                    if t["method"] in wanted and t["family"] in labels]
    summary = build_summary(plan, records, n_boot)
    timings = build_timings(plan, timings_rows)
    _atomic_write(out / "summary.json", json.dumps(summary, indent=2, sort_keys=True) + "\n")
    _atomic_write(out / "timings_summary.json", json.dumps(timings, indent=2, sort_keys=True) + "\n")
    _atomic_write(out / "summary.md", format_markdown(summary, timings) + "\n")
    if figures:
        from jppd_core import bench_figures

        bench_figures.write_figures(out, summary, timings, records)
    return {"summary": summary, "timings": timings, "text": terminal_table(summary)}


def terminal_table(summary: dict[str, Any]) -> str:
    """A compact success/collision table for the terminal."""
    rows = []
    for name in summary.get("family_order", list(summary["families"])):
        fam = summary["families"][name]
        for m in summary["methods"]:
            s = fam["methods"][m]["summary"]
            n = s["n_episodes"]
            rows.append((name, m, str(n), _pct(s["success_count"], n, s.get("success_rate_upper95")),
                         _pct(s["collision_count"], n, s.get("collision_rate_upper95"))))
    head = ("family", "method", "n", "success %", "collision %")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    fmt = "  ".join("{:<" + str(w) + "}" for w in widths)
    return "\n".join([fmt.format(*head)] + [fmt.format(*r) for r in rows])


# --------------------------------------------------------------------------------- committed records
def report_from_records(source: Any, n_boot: int | None = None) -> dict[str, Any]:
    """The report of a packed run (``jppd_core.records``), from its committed files alone.

    Args:
        source: a record folder, or a ``records.Records`` already loaded.
        n_boot: bootstrap resamples (default: what the run's report used).
    Returns:
        ``{"summary": summary.json's content, "timings": timings_summary.json's, "markdown": summary.md's
        text}``: for a folder packed by ``records.pack`` the markdown equals its ``summary.md``.
    """
    from jppd_core import records as rec

    r = source if isinstance(source, rec.Records) else rec.load(Path(source))
    episodes, _ = rec.select(r.plan, r.episodes)
    summary = build_summary(r.plan, episodes, r.plan.n_boot if n_boot is None else n_boot)
    timings = r.timings.get("per_method") or {}
    return {"summary": summary, "timings": timings, "markdown": format_markdown(summary, timings) + "\n"}


def write_report_from_records(folder: Path, out: Path, figures: bool = False) -> dict[str, Any]:
    """Write summary.json, timings_summary.json and summary.md (and with ``figures`` the bench's
    figures) of the record folder ``folder`` into ``out``; returns what ``report_from_records`` does."""
    from jppd_core.bench import _atomic_write

    rep = report_from_records(folder)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _atomic_write(out / "summary.json", json.dumps(rep["summary"], indent=2, sort_keys=True) + "\n")
    _atomic_write(out / "timings_summary.json", json.dumps(rep["timings"], indent=2, sort_keys=True) + "\n")
    _atomic_write(out / "summary.md", rep["markdown"])
    if figures:
        from jppd_core import bench_figures
        from jppd_core import records as rec

        r = rec.load(Path(folder))
        bench_figures.write_figures(out, rep["summary"], rep["timings"], rec.select(r.plan, r.episodes)[0])
    return rep
