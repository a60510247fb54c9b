"""Episode figures (PNG) and recordings (rerun ``.rrd``) read from an ``EpisodeHistory``.

Both observe a finished episode and never steer it. matplotlib is used through its Agg canvas
directly (no pyplot, so no global backend is switched); rerun is imported inside
``record_episode`` only, so importing this module pulls in neither. The recording goes straight
to a file: no viewer is spawned and no network port is opened.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from jppd_core.errors import UserError
from jppd_core.history import EpisodeHistory
from jppd_core.types import StaticMap

CLASS_COLOURS: dict[str, str] = {
    "pedestrian": "#1f77b4",
    "cart": "#ff7f0e",
    "wheelchair": "#2ca02c",
    "obstacle": "#9467bd",
}
OTHER_COLOUR = "#7f7f7f"
ROBOT_COLOUR = "#d62728"
CLEARANCE_CAP_M = 5.0  # the clearance axis stops here so the interesting band near 0 stays legible


class MissingDependencyError(UserError, ImportError):
    """An optional dependency is not installed; the message names the install command."""


def _class_colour(name: str) -> str:
    return CLASS_COLOURS.get(name, OTHER_COLOUR)


def _every_second(history: EpisodeHistory) -> int:
    """Stride of state rows closest to 1 s."""
    return max(1, int(round(1.0 / history.control_period)))


def _masked(positions: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(T, 2) positions with NaN where inactive (breaks the drawn line)."""
    out = np.array(positions, dtype=np.float64, copy=True)
    out[~np.asarray(active, dtype=bool)] = np.nan
    return out


def _collision_point(history: EpisodeHistory) -> np.ndarray | None:
    if history.collision_time is None:
        return None
    t = history.times
    x = np.interp(history.collision_time, t, history.robot_positions[:, 0])
    y = np.interp(history.collision_time, t, history.robot_positions[:, 1])
    return np.array([x, y])


YIELD_RADIUS_M = 3.0  # within this clearance of the robot ...
YIELD_OFFSET_M = 0.3  # ... and this far from the same-time twin position: "gave way"


def _yield_point(history: EpisodeHistory, i: int, n_states: int) -> tuple[int, float] | None:
    """(cycle, offset [m]) where participant ``i`` was farthest from its twin while near the robot."""
    twin = history.twin
    if twin is None:
        return None
    n = min(n_states, twin.positions.shape[0])
    both = np.asarray(history.participants.active[:n, i], bool) & np.asarray(twin.active[:n, i], bool)
    if not both.any():
        return None
    p, tw = history.participants.positions[:n, i], twin.positions[:n, i]
    near = np.linalg.norm(p - history.robot_positions[:n], axis=1) - history.robot_radius \
        - float(history.participant_radii[i]) <= YIELD_RADIUS_M
    offset = np.where(both & near, np.linalg.norm(p - tw, axis=1), 0.0)
    k = int(np.argmax(offset))
    return (k, float(offset[k])) if offset[k] >= YIELD_OFFSET_M else None


def _circle_polyline(cx: float, cy: float, r: float, n: int = 32) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n + 1)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def _sample_cycle(history: EpisodeHistory) -> int | None:
    """The cycle whose joint samples the figure shows: the closest approach to a participant."""
    have = [k for k, x in enumerate(history.plan_samples) if x.size]
    if not have:
        return None
    clear = np.asarray(history.min_clearance_per_cycle, dtype=float)
    if clear.size and np.isfinite(clear).any():
        per = np.min(np.where(np.isfinite(clear), clear, np.inf), axis=1)
        return int(min(have, key=lambda k: per[k]))
    return have[len(have) // 2]


def _draw_joint_samples(ax: Any, history: EpisodeHistory) -> float | None:
    """Draw one cycle's M robot samples, the selected plan and the M participant futures.

    Returns the cycle's time, or None when the planner recorded no samples.
    """
    k = _sample_cycle(history)
    if k is None:
        return None
    for path in history.plan_samples[k]:
        ax.plot(path[:, 0], path[:, 1], color=ROBOT_COLOUR, linewidth=0.8, alpha=0.45, zorder=6)
    if k < len(history.planned_trajectories) and len(history.planned_trajectories[k]):
        sel = history.planned_trajectories[k]
        ax.plot(sel[:, 0], sel[:, 1], color=ROBOT_COLOUR, linewidth=2.6, zorder=7)
    for rec in history.predictions:
        if rec.step != k:
            continue
        for j, pid in enumerate(rec.ids):
            cls = history.participant_classes[pid] if 0 <= pid < len(history.participant_classes) else "other"
            for m in range(rec.trajectories.shape[0]):
                fut = rec.trajectories[m, j]
                ax.plot(fut[:, 0], fut[:, 1], color=_class_colour(cls), linewidth=0.7, linestyle=":",
                        alpha=0.6, zorder=6)
    return float(history.times[k])


MAP_W_IN = (8.0, 15.0)  # [in] the map's width: at least, at most
MAP_H_IN = (1.8, 9.0)  # [in] the map's height: at least, at most (a square world gets 9 x 9 in)
TIME_PANEL_H_IN = (2.5, 3.5)  # [in] height of the clearance / speed panel under the map: at least, at most
ARROW_SPACING_M = 3.0  # one direction arrow per this much path [m]
LABEL_RADII_PT = (10, 18, 28, 40, 56, 76)  # leader lengths [pt] tried for a "gave way" label, shortest first
LABEL_DIRECTIONS = ((1, 1), (-1, 1), (1, -1), (-1, -1), (0, 1), (0, -1), (1, 0), (-1, 0))


def _map_view(history: EpisodeHistory, static_map: StaticMap,
              bounds: tuple[float, float, float, float] | None) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) [m]: the box the map shows, the walls, the paths and ``bounds`` with 0.5 m margin."""
    pts = [np.asarray(history.robot_positions, dtype=np.float64),
           np.asarray(history.start)[None], np.asarray(history.goal)[None]]
    trace = history.participants
    if np.asarray(trace.active).size:
        pts.append(np.asarray(trace.positions, dtype=np.float64)[np.asarray(trace.active, dtype=bool)].reshape(-1, 2))
    if len(static_map.segments):
        pts.append(np.asarray(static_map.segments, dtype=np.float64).reshape(-1, 2))
    if bounds is not None:
        pts.append(np.array([bounds[:2], bounds[2:]], dtype=np.float64))
    allp = np.concatenate([p for p in pts if len(p)], axis=0)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    return allp.min(axis=0) - 0.5, allp.max(axis=0) + 0.5


def _figure_size(view_w: float, view_h: float) -> tuple[float, float, float]:
    """(map width, map height, time panel height) [in] for a map view of ``view_w`` x ``view_h`` [m].

    The map spans the figure's width at equal aspect, so the figure takes the world's shape: a
    20 m x 1.8 m corridor gets a wide, short figure, a square plaza a square map.
    """
    aspect = view_w / max(view_h, 1e-6)
    map_w = float(np.clip(MAP_H_IN[1] * aspect, *MAP_W_IN))
    map_h = float(np.clip(map_w / aspect, *MAP_H_IN))
    return map_w, map_h, float(np.clip(2.0 + 0.25 * map_h, *TIME_PANEL_H_IN))


def _runs(active: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) row ranges where ``active`` is True."""
    d = np.diff(np.concatenate([[0], np.asarray(active, dtype=np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _arrow_spans(positions: np.ndarray, active: np.ndarray, spacing_m: float = ARROW_SPACING_M,
                 back_m: float = 0.4) -> list[tuple[int, int]]:
    """(tail, head) rows of direction arrows: a head every ``spacing_m`` [m] of travel.

    The first head is half a spacing in; the tail is ``back_m`` [m] of path behind it. A path
    shorter than half a spacing gets one arrow at its middle, one under 2 ``back_m`` none.
    """
    out = []
    for r0, r1 in _runs(active):
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions[r0:r1], axis=0), axis=1))])
        if s[-1] < 2.0 * back_m:
            continue
        marks = np.arange(0.5 * spacing_m, s[-1], spacing_m)
        for m in marks if marks.size else [0.5 * s[-1]]:
            head = int(np.searchsorted(s, m))
            tail = min(int(np.searchsorted(s, m - back_m)), head - 1)
            out.append((r0 + tail, r0 + head))
    return out


def _place_labels(ax: Any, renderer: Any, items: Sequence[tuple[np.ndarray, str, str]],
                  avoid_xy: np.ndarray) -> list[tuple[np.ndarray, str, str]]:
    """Add the labels ``items`` (anchor xy [m], text, colour) to ``ax`` so that none overlaps another.

    Greedy, in display space, in the given order: each label tries leader lengths
    ``LABEL_RADII_PT`` in ``LABEL_DIRECTIONS`` and takes the first spot inside the map that
    overlaps no placed label and covers none of ``avoid_xy`` [m] (robot path, yield points); then
    the first spot that only overlaps no label. Needs the layout fixed. Returns the items that
    found no spot (not drawn).
    """
    from matplotlib.text import Text
    from matplotlib.transforms import Bbox

    frame = ax.get_window_extent(renderer)
    avoid = ax.transData.transform(np.asarray(avoid_xy, dtype=np.float64).reshape(-1, 2))
    px_per_pt = ax.figure.dpi / 72.0
    placed: list[Any] = []
    left_out = []
    candidates = [(strict, r, d) for strict in (True, False) for r in LABEL_RADII_PT for d in LABEL_DIRECTIONS]
    for xy, text, col in items:
        ann = ax.annotate(text, tuple(xy), xytext=(0, 0), textcoords="offset points", fontsize=8, color=col,
                          bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "edgecolor": col,
                                "linewidth": 0.6, "alpha": 0.9},
                          arrowprops={"arrowstyle": "-", "color": col, "lw": 0.8, "shrinkA": 0, "shrinkB": 2},
                          zorder=9, gid="yield-label", in_layout=False)
        ann.update_positions(renderer)
        size = Text.get_window_extent(ann, renderer).size  # [px]; the same at every spot
        anchor = ax.transData.transform(np.asarray(xy, dtype=np.float64))
        for strict, r, (ux, uy) in candidates:
            offset = np.array([ux, uy], dtype=np.float64) * r / np.hypot(ux, uy)
            # the text's box at this offset, aligned to lie on the far side of the point, with
            # 3 px for its background's pad
            lo = anchor + offset * px_per_pt - 0.5 * (1 - np.array([ux, uy])) * size
            box = Bbox([lo, lo + size]).padded(3.0)
            inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
            if inside and not any(box.overlaps(b) for b in placed) and not (strict and box.count_contains(avoid)):
                ann.xyann = tuple(offset)
                ann.set_horizontalalignment({1: "left", 0: "center", -1: "right"}[ux])
                ann.set_verticalalignment({1: "bottom", 0: "center", -1: "top"}[uy])
                placed.append(box)
                break
        else:
            ann.remove()
            left_out.append((xy, text, col))
    return left_out


def plot_episode(
    history: EpisodeHistory,
    static_map: StaticMap,
    path: Path | str,
    title: str | None = None,
    *,
    bounds: tuple[float, float, float, float] | None = None,
    near_miss_m: float = 0.2,
) -> Path:
    """Write a PNG: the map with every path on top, clearance and speed over time below.

    The map spans the figure's width at equal aspect (``_figure_size``); the legend sits above
    it and the robot-time colourbar beside it, both outside the map.

    Args:
        history: the episode (world frame).
        static_map: walls and props, world frame.
        path: output ``.png``.
        title: figure title; default names scenario, planner, seed and outcome.
        bounds: (xmin, ymin, xmax, ymax) [m] world bounds drawn as a dashed box; default none,
            and the view fits the map and the paths.
        near_miss_m: [m] threshold line on the clearance panel.

    Returns:
        ``path``.
    """
    path = Path(path)
    fig = episode_figure(history, static_map, title, bounds=bounds, near_miss_m=near_miss_m)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=fig.dpi, bbox_inches="tight", pad_inches=0.15)
    return path


def episode_figure(
    history: EpisodeHistory,
    static_map: StaticMap,
    title: str | None = None,
    *,
    bounds: tuple[float, float, float, float] | None = None,
    near_miss_m: float = 0.2,
) -> Any:
    """The matplotlib ``Figure`` that ``plot_episode`` saves (same arguments), its layout fixed.

    Artists the tests count carry a gid: ``participant-start``, ``participant-arrow``,
    ``robot-arrow``, ``yield-point``, ``yield-label`` and ``yield-overflow`` (the list of those
    who gave way but found no room for a label, under the figure).
    """
    from matplotlib import colormaps, colors
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, FancyArrowPatch, Polygon, Rectangle

    times = np.asarray(history.times, dtype=np.float64)
    robot = np.asarray(history.robot_positions, dtype=np.float64)
    n_states = times.shape[0]
    stride = _every_second(history)
    norm = colors.Normalize(vmin=float(times[0]), vmax=float(max(times[-1], times[0] + 1e-9)))
    cmap = colormaps["viridis"]
    lo, hi = _map_view(history, static_map, bounds)

    fig = Figure(dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    # map on top, as wide as the figure; the time panel under it
    map_w, map_h, time_h = _figure_size(*(hi - lo))
    ax_map, ax_t = fig.subplots(2, 1, height_ratios=[map_h, time_h])
    fig.suptitle(
        title or f"{history.scenario}  |  {history.planner}  |  seed {history.episode_seed}  |  {history.outcome}",
        fontsize=15,
    )

    # --- static map
    if len(static_map.segments):
        ax_map.add_collection(LineCollection(static_map.segments, colors="black", linewidths=2.0, zorder=2))
    for cx, cy, r in static_map.discs:
        ax_map.add_patch(Circle((cx, cy), r, facecolor="0.75", edgecolor="0.3", zorder=2))
    for poly in static_map.polygons:
        ax_map.add_patch(Polygon(poly, closed=True, facecolor="0.75", edgecolor="0.3", zorder=2))
    if bounds is not None:
        ax_map.add_patch(Rectangle(bounds[:2], bounds[2] - bounds[0], bounds[3] - bounds[1],
                                   fill=False, linestyle="--", edgecolor="0.4", zorder=1))

    # --- participants: thin class-colour paths from a hollow start circle, an arrow every
    # ARROW_SPACING_M, the final footprint with the id; those who gave way stand out.
    trace = history.participants
    n_part = int(np.asarray(history.participant_radii).shape[0])
    classes_seen: list[str] = []
    yields: list[tuple[float, int, np.ndarray, str]] = []  # (offset [m], id, where, colour)
    for i in range(n_part):
        cls = history.participant_classes[i] if i < len(history.participant_classes) else "other"
        col = _class_colour(cls)
        if cls not in classes_seen:
            classes_seen.append(cls)
        act = np.asarray(trace.active[:, i], dtype=bool)
        if not act.any():
            continue
        p = _masked(trace.positions[:, i], act)
        yielded = _yield_point(history, i, n_states)
        width, alpha = (1.5, 0.9) if yielded is not None else (0.8, 0.35)
        ax_map.plot(p[:, 0], p[:, 1], color=col, linewidth=width, alpha=alpha, zorder=3)
        for r0, _ in _runs(act):
            ax_map.plot(*p[r0], marker="o", markersize=6, markerfacecolor="white", markeredgecolor=col,
                        markeredgewidth=1.3, alpha=max(alpha, 0.7), linestyle="none", zorder=4,
                        gid="participant-start")
        for tail, head in _arrow_spans(p, act):
            ax_map.add_patch(FancyArrowPatch(tuple(p[tail]), tuple(p[head]), arrowstyle="-|>", mutation_scale=10,
                                             color=col, alpha=max(alpha, 0.7), linewidth=0.8, shrinkA=0,
                                             shrinkB=0, zorder=4, gid="participant-arrow"))
        if yielded is not None:
            k, offset = yielded
            yields.append((offset, i, p[k], col))
            ax_map.plot(*p[k], marker="D", markersize=5, markerfacecolor=col, markeredgecolor="black",
                        markeredgewidth=0.6, linestyle="none", zorder=8, gid="yield-point")
        last = np.flatnonzero(act)[-1]
        ax_map.add_patch(Circle(tuple(p[last]), float(history.participant_radii[i]), facecolor=col,
                                alpha=0.25, edgecolor=col, zorder=3))
        ax_map.annotate(str(i), tuple(p[last]), fontsize=7, color=col, ha="center", va="center", zorder=4)
        if history.twin is not None:
            tw_act = np.asarray(history.twin.active[:n_states, i], dtype=bool)
            tw = _masked(history.twin.positions[:n_states, i], tw_act)
            ax_map.plot(tw[:, 0], tw[:, 1], color=col, linewidth=1.2 if yielded is not None else 0.8,
                        linestyle="--", alpha=0.75 if yielded is not None else 0.25, zorder=3)

    # --- robot: a black-edged path coloured by time (no participant looks like it), footprints
    # every ~1 s, direction arrows, a square start and the goal star
    if n_states > 1:
        ax_map.plot(robot[:, 0], robot[:, 1], color="black", linewidth=4.6, solid_capstyle="round", zorder=5)
        segs = np.stack([robot[:-1], robot[1:]], axis=1)
        lc = LineCollection(segs, cmap=cmap, norm=norm, linewidths=2.8, zorder=5)
        lc.set_array(0.5 * (times[:-1] + times[1:]))
        ax_map.add_collection(lc)
        # about 0.2 in wide and nearly as tall as the map, whatever the map's shape
        cbar = fig.colorbar(lc, ax=ax_map, location="right", fraction=0.05, pad=0.01, shrink=0.9,
                            aspect=float(np.clip(0.9 * map_h / 0.2, 5.0, 40.0)))
        cbar.set_label("robot time [s]", fontsize=10)
    for k in range(0, n_states, stride):
        ax_map.add_patch(Circle(tuple(robot[k]), history.robot_radius, fill=False,
                                edgecolor=cmap(norm(times[k])), linewidth=0.9, zorder=5))
    for tail, head in _arrow_spans(robot, np.ones(n_states, bool)):
        ax_map.add_patch(FancyArrowPatch(tuple(robot[tail]), tuple(robot[head]), arrowstyle="-|>", mutation_scale=22,
                                         facecolor=cmap(norm(times[head])), edgecolor="black", linewidth=0.8,
                                         shrinkA=0, shrinkB=0, zorder=6, gid="robot-arrow"))
    ax_map.plot(*history.start, marker="s", markersize=10, color="white", markeredgecolor="black",
                markeredgewidth=1.5, zorder=6)
    ax_map.plot(*history.goal, marker="*", markersize=17, color="gold", markeredgecolor="black", zorder=6)
    ax_map.add_patch(Circle(tuple(history.goal), history.goal_tolerance, fill=False, edgecolor="goldenrod",
                            linestyle="--", linewidth=1.5, zorder=6))
    hit = _collision_point(history)
    if hit is not None:
        ax_map.plot(*hit, marker="X", markersize=18, color=ROBOT_COLOUR, markeredgecolor="black", zorder=7)
        ax_map.add_patch(Circle(tuple(hit), history.robot_radius, fill=False, edgecolor=ROBOT_COLOUR,
                                linewidth=2.0, zorder=7))

    shown = _draw_joint_samples(ax_map, history)

    # All of it is clipped to the map: leaving it out of the layout's and the tight box's extent
    # sums changes nothing drawn and saves most of their time.
    for artist in [*ax_map.lines, *ax_map.patches, *ax_map.collections, *ax_map.texts]:
        artist.set_in_layout(False)

    # --- view and legend
    # The view is the walls, paths and bounds (not the joint samples). "datalim": the map fills
    # its row at equal aspect, widening the view rather than leaving blank bands beside it.
    ax_map.dataLim.set_points(np.array([lo, hi]))
    ax_map.margins(0.0)
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.set_xlabel("x [m]", fontsize=11)
    ax_map.set_ylabel("y [m]", fontsize=11)
    ax_map.grid(True, alpha=0.25)
    handles = [
        Line2D([], [], color=cmap(0.6), linewidth=2.8, marker=">", markeredgecolor="black",
               label="robot (colour = time; arrows: direction)"),
        Line2D([], [], marker="s", color="white", markeredgecolor="black", linestyle="none", markersize=8,
               label="robot start"),
        Line2D([], [], marker="*", color="gold", markeredgecolor="black", linestyle="none", markersize=13,
               label=f"goal (+/- {history.goal_tolerance:g} m)"),
    ]
    handles += [Line2D([], [], color=_class_colour(c), marker=">", markersize=5, linewidth=1.0, label=c)
                for c in classes_seen]
    if n_part:
        handles.append(Line2D([], [], marker="o", color="0.3", markerfacecolor="white", linestyle="none",
                              markersize=6, label="participant start"))
    if yields:
        handles.append(Line2D([], [], marker="D", color="0.5", markeredgecolor="black", linestyle="none",
                              markersize=5, label="#i  d m: participant i gave way by d m here"))
    if history.twin is not None and n_part:
        handles.append(Line2D([], [], color="0.3", linestyle="--", linewidth=1.0, label="counterfactual twin"))
    if shown is not None:
        handles.append(Line2D([], [], color=ROBOT_COLOUR, linewidth=0.8, alpha=0.5,
                              label=f"joint samples at t = {shown:.1f} s (robot; people dotted)"))
        handles.append(Line2D([], [], color=ROBOT_COLOUR, linewidth=2.6, label="selected plan"))
    if hit is not None:
        handles.append(Line2D([], [], marker="X", color=ROBOT_COLOUR, markeredgecolor="black", linestyle="none",
                              markersize=12, label=f"collision ({history.collision_with or '?'})"))
    fig_w = map_w + 1.5  # + the y axis' labels and the colourbar
    ncol = max(1, min(len(handles), int(fig_w // 3.2)))
    summary = None
    if history.twin is not None and n_part:
        summary = (f"{len(yields)} participant(s) gave way to the robot by >= {YIELD_OFFSET_M:g} m "
                   "(solid: with the robot, dashed: counterfactual twin)")
    # above the map, outside it, so it never hides geometry (the layout makes room for it)
    ax_map.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=ncol, fontsize=9,
                  frameon=False, title=summary, title_fontsize=10)

    # --- clearance and speed over time
    t_cyc = times[: history.steps]
    clear = np.asarray(history.min_clearance_per_cycle, dtype=np.float64).reshape(history.steps, -1)
    part_min = clear.min(axis=1) if clear.shape[1] else np.full(history.steps, np.inf)
    part_min = np.where(np.isfinite(part_min), part_min, np.nan)
    static_c = np.asarray(history.min_static_clearance_per_cycle, dtype=np.float64)
    static_c = np.where(np.isfinite(static_c), static_c, np.nan)
    if history.steps:
        ax_t.step(t_cyc, part_min, where="post", color="#1f77b4", linewidth=2.0, label="min clearance to participants")
        ax_t.step(t_cyc, static_c, where="post", color="0.35", linewidth=1.6, label="clearance to walls and props")
    ax_t.axhline(near_miss_m, color="#ff7f0e", linestyle="--", linewidth=1.3, label=f"near miss ({near_miss_m:g} m)")
    ax_t.axhline(0.0, color=ROBOT_COLOUR, linewidth=1.3, label="contact (0 m)")
    if history.collision_time is not None:
        ax_t.axvline(history.collision_time, color=ROBOT_COLOUR, linestyle=":", linewidth=1.5)
    finite = np.concatenate([part_min[np.isfinite(part_min)], static_c[np.isfinite(static_c)]])
    top = min(float(finite.max()) + 0.2, CLEARANCE_CAP_M) if finite.size else 1.0
    bottom = min(float(finite.min()) - 0.1, -0.1) if finite.size else -0.1
    ax_t.set_ylim(bottom, max(top, near_miss_m + 0.3))
    ax_t.set_xlim(float(times[0]), float(times[-1]) if n_states > 1 else float(times[0]) + 1.0)
    ax_t.set_xlabel("time [s]", fontsize=11)
    ax_t.set_ylabel(f"clearance [m]\n(axis capped at {CLEARANCE_CAP_M:g} m)", fontsize=10)
    ax_t.grid(True, alpha=0.3)
    ax_s = ax_t.twinx()
    speed = np.hypot(history.robot_velocities[:, 0], history.robot_velocities[:, 1])
    ax_s.plot(times, speed, color="#2ca02c", linewidth=1.3, alpha=0.8, label="robot speed")
    ax_s.axhline(history.max_speed, color="#2ca02c", linestyle=":", linewidth=1.0, alpha=0.7)
    ax_s.set_ylim(0.0, 1.15 * max(history.max_speed, float(np.nanmax(speed)) if speed.size else 0.0, 1e-3))
    ax_s.set_ylabel("robot speed [m/s]", color="#2ca02c", fontsize=10)
    ax_s.tick_params(axis="y", colors="#2ca02c")
    h1, l1 = ax_t.get_legend_handles_labels()
    h2, l2 = ax_s.get_legend_handles_labels()
    ax_t.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=9, framealpha=0.85)
    ax_t.set_title(f"outcome: {history.outcome}", fontsize=11)

    # --- the figure's height: lay out once, measure what the titles, legend and tick labels take,
    # then give the map's row the view's aspect at the width it got
    fig.set_size_inches(fig_w, map_h + time_h + 2.5)
    fig.draw_without_rendering()
    fig_h = fig.get_size_inches()[1]
    fixed = fig_h * (1.0 - ax_map.get_position().height - ax_t.get_position().height)
    want = float(np.clip(ax_map.get_position().width * fig_w * (hi - lo)[1] / (hi - lo)[0], *MAP_H_IN))
    ax_map.get_subplotspec().get_gridspec().set_height_ratios([want, time_h])
    fig.set_size_inches(fig_w, fixed + want + time_h)
    ax_map.autoscale_view()  # back to the view: each layout pass widened it for its own box

    # --- "gave way" labels, placed once the layout is final (they work in display space);
    # the largest offsets first, so they get the spots closest to their points
    fig.draw_without_rendering()
    fig.set_layout_engine("none")
    if yields:
        yields.sort(key=lambda y: (-y[0], y[1]))
        avoid = np.concatenate([robot, [y[2] for y in yields], [history.start, history.goal]])
        left_out = _place_labels(ax_map, fig.canvas.get_renderer(),
                                 [(xy, f"#{i} {off:.1f} m", col) for off, i, xy, col in yields], avoid)
        if left_out:  # below the figure: the tight bounding box at save time takes it in
            listed = ", ".join(text for _, text, _ in left_out)
            fig.text(0.01, 0.0, textwrap.fill(f"gave way, no room for a label on the map: {listed}",
                                              int(fig_w * 12)), fontsize=9, va="top", gid="yield-overflow")
    return fig


def _rgba(hex_colour: str, alpha: float = 1.0) -> tuple[int, int, int, int]:
    h = hex_colour.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16), int(round(255 * alpha))


def record_episode(
    history: EpisodeHistory,
    static_map: StaticMap,
    path: Path | str,
    *,
    plans: Mapping[int, np.ndarray] | Sequence[np.ndarray | None] | None = None,
    application_id: str = "jppd",
    prediction_samples: int = 3,
) -> Path:
    """Write a rerun ``.rrd`` recording of the episode on the ``sim_time`` timeline.

    Entities: ``world/map/*`` (LineStrips2D, static), ``world/start``, ``world/goal``,
    ``world/robot`` (Points2D with its radius), ``world/participants`` (active ones: radii, class
    colours, ids as labels), ``world/twin``, ``world/robot/plan`` (when ``plans`` has the cycle),
    ``world/predictions`` (first ``prediction_samples`` forecast samples) and scalar series under
    ``metrics/``. The stream writes only to ``path``: no viewer, no network.

    Args:
        history: the episode (world frame).
        static_map: walls and props, world frame.
        path: output ``.rrd``.
        plans: per control cycle, the robot's planned trajectory (K, 2) [m] in the world frame
            (the history does not store plans); a mapping cycle -> array or a sequence with
            ``None`` gaps.
        application_id: rerun application id.
        prediction_samples: forecast samples drawn per recorded prediction.

    Returns:
        ``path``.

    Raises:
        MissingDependencyError: rerun-sdk is not installed.
    """
    try:
        import rerun as rr
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MissingDependencyError(
            ["record_episode needs the rerun SDK, which is not installed: pip install rerun-sdk"]
        ) from exc

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(
        application_id,
        recording_id=f"{history.scenario}-{history.planner}-{history.episode_seed}",
    )
    rec.save(path)  # file sink first: nothing is buffered for, or sent to, a viewer
    rec.set_log_time_enabled(False)  # only sim_time: the file does not carry wall-clock timelines
    rec.set_log_tick_enabled(False)

    # --- static
    if len(static_map.segments):
        rec.log("world/map/walls", rr.LineStrips2D(np.asarray(static_map.segments), colors=[(20, 20, 20, 255)]),
                static=True)
    props = [_circle_polyline(cx, cy, r) for cx, cy, r in static_map.discs]
    props += [np.concatenate([p, p[:1]], axis=0) for p in static_map.polygons]
    if props:
        rec.log("world/map/props", rr.LineStrips2D(props, colors=[(90, 90, 90, 255)]), static=True)
    rec.log("world/start", rr.Points2D([history.start], radii=[0.1], colors=[(255, 255, 255, 255)], labels=["start"]),
            static=True)
    rec.log("world/goal", rr.LineStrips2D([_circle_polyline(*history.goal, history.goal_tolerance)],
                                          colors=[(218, 165, 32, 255)], labels=["goal"]), static=True)

    n_states = int(history.times.shape[0])
    n_part = int(np.asarray(history.participant_radii).shape[0])
    classes = tuple(history.participant_classes) + ("other",) * max(0, n_part - len(history.participant_classes))
    part_rgba = np.array([_rgba(_class_colour(c)) for c in classes[:n_part]], dtype=np.uint8).reshape(-1, 4)
    twin_rgba = np.array([_rgba(_class_colour(c), 0.35) for c in classes[:n_part]], dtype=np.uint8).reshape(-1, 4)
    labels = np.array([f"{i} {classes[i]}" for i in range(n_part)], dtype=object)
    radii = np.asarray(history.participant_radii, dtype=np.float32)
    plan_at = _plans_by_cycle(plans)
    preds_at: dict[int, Any] = {p.step: p for p in history.predictions}
    clear = np.asarray(history.min_clearance_per_cycle, dtype=np.float64).reshape(history.steps, -1)

    for k in range(n_states):
        rec.set_time("sim_time", duration=float(history.times[k]))
        rec.log("world/robot", rr.Points2D([history.robot_positions[k]], radii=[history.robot_radius],
                                           colors=[_rgba(ROBOT_COLOUR)], labels=["robot"]))
        act = np.asarray(history.participants.active[k], dtype=bool)
        rec.log("world/participants", rr.Points2D(history.participants.positions[k][act], radii=radii[act],
                                                  colors=part_rgba[act], labels=list(labels[act])))
        if history.twin is not None and k < history.twin.positions.shape[0]:
            tact = np.asarray(history.twin.active[k], dtype=bool)
            rec.log("world/twin", rr.Points2D(history.twin.positions[k][tact], radii=radii[tact],
                                              colors=twin_rgba[tact]))
        plan = plan_at.get(k)
        if plan is not None:
            traj = np.concatenate([history.robot_positions[k][None], np.asarray(plan, dtype=np.float64).reshape(-1, 2)])
            rec.log("world/robot/plan", rr.LineStrips2D([traj], colors=[_rgba(ROBOT_COLOUR, 0.8)]))
        pred = preds_at.get(k)
        if pred is not None:
            traj = np.asarray(pred.trajectories, dtype=np.float64)[:prediction_samples]  # (M', N, K, 2)
            strips = traj.reshape(-1, traj.shape[-2], 2)
            rec.log("world/predictions", rr.LineStrips2D(list(strips), colors=[(120, 120, 200, 120)]))
        rec.log("metrics/speed", rr.Scalars([float(np.hypot(*history.robot_velocities[k]))]))
        if k < history.steps:
            m = clear[k].min() if clear.shape[1] else np.inf
            if np.isfinite(m):
                rec.log("metrics/clearance/participants", rr.Scalars([float(m)]))
            s = float(history.min_static_clearance_per_cycle[k])
            if np.isfinite(s):
                rec.log("metrics/clearance/static", rr.Scalars([s]))

    rec.flush()
    rec.disconnect()  # closes the file sink (writes the footer)
    return path


def _plans_by_cycle(plans: Mapping[int, np.ndarray] | Sequence[np.ndarray | None] | None) -> dict[int, np.ndarray]:
    if plans is None:
        return {}
    if isinstance(plans, Mapping):
        return {int(k): v for k, v in plans.items() if v is not None}
    return {k: v for k, v in enumerate(plans) if v is not None}
