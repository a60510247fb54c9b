"""Bench figures (matplotlib Agg canvas, no pyplot state).

- ``rates_vs_obstacles.png``: success and collision rate against the swept obstacle count, one line
  per method, Wilson 95 % intervals (only when the suite has a sweep);
- ``latency.png``: per-stage latency median (bar) and p95 (whisker) per method;
- ``clearance.png``: distribution of each episode's minimum clearance per method and family.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from jppd_core import stats


def _figure(w: float, h: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def rates_vs_obstacles(summary: dict[str, Any], path: Path) -> Path | None:
    """Success and collision rate [%] against the sweep value; None when nothing is swept."""
    swept = [(name, f) for name, f in summary["families"].items() if f.get("sweep")]
    if not swept:
        return None
    key = swept[0][1]["sweep"]["key"]
    swept = [(n, f) for n, f in swept if f["sweep"]["key"] == key]
    swept.sort(key=lambda nf: float(nf[1]["sweep"]["value"]))
    xs = np.array([float(f["sweep"]["value"]) for _, f in swept])
    fig = _figure(11, 4.2)
    axes = fig.subplots(1, 2)
    for ax, outcome in zip(axes, ("success", "collision")):
        for j, m in enumerate(summary["methods"]):
            ys, lo, hi = [], [], []
            for _, f in swept:
                s = f["methods"][m]["summary"]
                n, k = s["n_episodes"], s[f"{outcome}_count"]
                w = stats.wilson_interval(k, n) if n else (np.nan, np.nan)
                ys.append(100.0 * k / n if n else np.nan)
                lo.append(100.0 * w[0])
                hi.append(100.0 * w[1])
            ys_a = np.array(ys)
            err = np.vstack([ys_a - np.array(lo), np.array(hi) - ys_a])
            ax.errorbar(xs + (j - len(summary["methods"]) / 2) * 0.08, ys_a, yerr=err, marker="o",
                        capsize=3, label=m)
        ax.set_xlabel(key.rsplit(".", 1)[-1].replace("_", " ") + " (obstacles)")
        ax.set_ylabel(f"{outcome} rate [%]")
        ax.set_ylim(-2, 102)
        ax.set_xticks(xs)
        ax.grid(alpha=0.3)
        ax.set_title(f"{outcome} (Wilson 95 % intervals)")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{summary['suite']}: outcome against obstacle count")
    fig.savefig(path)
    return path


def latency_bars(timings: dict[str, Any], path: Path) -> Path | None:
    """Grouped bars: median per stage and method, whisker to p95 [ms], log scale."""
    methods = [m for m, t in timings.items() if t["stages"]]
    if not methods:
        return None
    stages = sorted({s for m in methods for s in timings[m]["stages"]})
    fig = _figure(max(8, 1.3 * len(stages) * max(1, len(methods)) / 2), 4.5)
    ax = fig.subplots()
    width = 0.8 / len(methods)
    x = np.arange(len(stages))
    for j, m in enumerate(methods):
        med = np.array([timings[m]["stages"].get(s, {}).get("median_ms") or np.nan for s in stages], dtype=float)
        p95 = np.array([timings[m]["stages"].get(s, {}).get("p95_ms") or np.nan for s in stages], dtype=float)
        pos = x + (j - (len(methods) - 1) / 2) * width
        ax.bar(pos, np.maximum(med, 1e-3), width, label=m)
        ax.errorbar(pos, np.maximum(med, 1e-3), yerr=[np.zeros_like(med), np.maximum(p95 - med, 0)],
                    fmt="none", ecolor="k", capsize=2, lw=0.8)
    ax.set_xticks(x, stages)
    ax.set_yscale("log")
    ax.set_ylabel("latency per cycle [ms] (bar median, whisker p95)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, ncols=min(6, len(methods)))
    ax.set_title("per-stage latency (wall-clock)")
    fig.savefig(path)
    return path


def clearance_distributions(summary: dict[str, Any], records: list[dict], path: Path) -> Path | None:
    """Box plots of per-episode min clearance [m], one panel per family, one box per method."""
    families = [n for n, f in summary["families"].items() if len(f["members"]) == 1]
    methods = summary["methods"]
    if not records or not families:
        return None
    cols = min(3, len(families))
    rows = int(np.ceil(len(families) / cols))
    fig = _figure(max(6.5, 4.2 * cols), 3.4 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, fam in zip(axes, families):
        data = []
        for m in methods:
            v = [r.get("min_clearance_m") for r in records if r["family"] == fam and r["method"] == m]
            data.append(np.array([float(x) for x in v if x is not None and np.isfinite(float(x))]))
        keep = [i for i, d in enumerate(data) if d.size]
        if keep:
            ax.boxplot([data[i] for i in keep], tick_labels=[methods[i] for i in keep], showfliers=True)
        ax.axhline(0.0, color="r", lw=0.8)
        ax.set_title(fam, fontsize=9)
        ax.set_ylabel("min clearance [m]")
        ax.tick_params(axis="x", labelrotation=45, labelsize=7)
        ax.grid(alpha=0.3, axis="y")
    for ax in axes[len(families):]:
        ax.set_visible(False)
    fig.suptitle("per-episode min clearance to participants (red line: contact)", fontsize=10)
    fig.savefig(path)
    return path


def write_figures(out: Path, summary: dict[str, Any], timings: dict[str, Any], records: list[dict]) -> list[Path]:
    """Write every figure that has data into ``out``; returns the paths written."""
    made = [rates_vs_obstacles(summary, out / "rates_vs_obstacles.png"),
            latency_bars(timings, out / "latency.png"),
            clearance_distributions(summary, records, out / "clearance.png")]
    return [p for p in made if p is not None]
