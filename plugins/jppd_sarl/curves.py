"""``curves.png`` of a SARL training log: the losses and the returns.

Panels: imitation's regression loss per epoch; RL's TD loss per episode (moving mean); the
discounted return of each RL episode from its first state (dots, moving mean; the ``orca``
demonstrations' mean as a line); outcome shares of the RL episodes (moving) and of the greedy
evaluations (markers).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def moving(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over at most ``window`` values (the first values use what exists)."""
    x = np.asarray(x, dtype=float)
    c = np.cumsum(np.insert(x, 0, 0.0))
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(0, i - window)
    return (c[i] - c[lo]) / (i - lo)


def write_curves(log: list[dict[str, Any]], path: Path, window: int = 50) -> None:
    """Write the four panels of ``log`` (``TrainingRun.log`` records) to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fit = [r for r in log if r["phase"] == "il_fit"]
    demos = [r for r in log if r["phase"] == "il_demo"]
    rl = [r for r in log if r["phase"] == "rl"]
    evals = [r for r in log if r["phase"] == "eval"]
    fig, ax = plt.subplots(1, 4, figsize=(17, 3.4))
    if fit:
        ax[0].plot([r["epoch"] + 1 for r in fit], [r["loss"] for r in fit], "o-", ms=3)
        ax[0].set_yscale("log")
    ax[0].set_title("imitation: value MSE")
    ax[0].set_xlabel("epoch")
    episodes = np.array([r["episode"] + 1 for r in rl])
    losses = [(r["episode"] + 1, r["loss"]) for r in rl if r.get("loss") is not None]
    if losses:
        e, v = map(np.array, zip(*losses))
        ax[1].plot(e, v, ".", alpha=0.25, ms=3)
        ax[1].plot(e, moving(v, window), "-")
        ax[1].set_yscale("log")
    ax[1].set_title("RL: TD MSE per episode")
    if rl:
        ret = np.array([r["return"] for r in rl])
        ax[2].plot(episodes, ret, ".", alpha=0.25, ms=3, label="episode")
        ax[2].plot(episodes, moving(ret, window), "-", label=f"mean of {window}")
        for name, style in (("success", "-"), ("collision", "--"), ("timeout", ":")):
            ax[3].plot(episodes, moving(np.array([r["outcome"] == name for r in rl], float), window), style, label=name)
    if demos:
        ax[2].axhline(float(np.mean([r["return"] for r in demos])), color="gray", lw=1, label="orca demos")
    if evals:
        x = [r["after_rl_episodes"] for r in evals]
        ax[2].plot(x, [r["return"] for r in evals], "ks", ms=4, label="greedy eval")
        ax[3].plot(x, [r["success"] for r in evals], "ks", ms=4, label="greedy success")
        ax[3].plot(x, [r["collision"] for r in evals], "rx", ms=5, label="greedy collision")
    ax[2].set_title("discounted return")
    ax[3].set_title(f"RL outcomes (moving {window})")
    ax[3].set_ylim(-0.02, 1.02)
    for a in ax[1:]:
        a.set_xlabel("RL episode")
    for a in ax[2:]:
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
