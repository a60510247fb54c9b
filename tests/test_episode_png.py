"""The episode PNG reads at a glance (issue 20 item 16): labels that do not overlap, start
markers and direction arrows, a map as wide as the figure (jppd_core.record.episode_figure)."""

from __future__ import annotations

import numpy as np
from test_record import make_history, make_map

from jppd_core.history import ParticipantTrace
from jppd_core.record import _arrow_spans, _place_labels, episode_figure
from jppd_core.types import StaticMap


def _by_gid(fig, gid: str) -> list:
    return fig.findobj(match=lambda a: a.get_gid() == gid)


def _boxes_overlap(boxes) -> list[tuple[int, int]]:
    return [(a, b) for a in range(len(boxes)) for b in range(a + 1, len(boxes)) if boxes[a].overlaps(boxes[b])]


def crowded_history(n: int = 32):
    """make_history's episode with ``n`` participants bunched within 1.5 m of the robot's path,
    each displaced from its twin by 0.4-1.2 m: all of them gave way, at nearly the same spot."""
    h = make_history(collision=False, with_twin=True)
    steps = h.times.size
    rng = np.random.default_rng(3)
    centre = h.robot_positions[steps // 2]
    base = centre + rng.uniform(-1.5, 1.5, size=(n, 2))
    drift = np.linspace(-0.5, 0.5, steps)[:, None, None] * rng.normal(size=(1, n, 2))
    pos = base[None] + drift
    twin = pos + np.linspace(0.4, 1.2, n)[None, :, None] * np.array([0.0, 1.0])
    active = np.ones((steps, n), bool)
    vel = np.gradient(pos, h.control_period, axis=0)
    h.participants = ParticipantTrace(pos, vel, active)
    h.twin = ParticipantTrace(twin, vel, active)
    h.participant_radii = np.full(n, 0.25)
    h.participant_pref_speeds = np.full(n, 0.8)
    h.participant_classes = ("pedestrian",) * n
    h.participant_reactive = np.ones(n, bool)
    d = np.linalg.norm(h.robot_positions[:-1, None] - pos[:-1], axis=-1) - h.robot_radius - 0.25
    h.min_clearance_per_cycle = d
    h.predictions = []
    return h


def corridor():
    """A 20 m x 1.8 m corridor, the robot walking it end to end, two people coming the other way."""
    h = make_history(collision=False, with_twin=True)
    t = h.times
    s = (t / t[-1])[:, None]
    h.start, h.goal = np.array([1.0, 0.9]), np.array([19.0, 0.9])
    h.robot_positions = h.start + s * (h.goal - h.start)
    h.robot_velocities = np.gradient(h.robot_positions, h.control_period, axis=0)
    pos = np.stack([np.c_[18.0 - 1.2 * t, np.full_like(t, 0.5)], np.c_[16.0 - 1.0 * t, np.full_like(t, 1.3)],
                    np.c_[3.0 + 0.3 * t, np.full_like(t, 1.4)]], axis=1)
    h.participants = ParticipantTrace(pos, np.gradient(pos, h.control_period, axis=0), np.ones(pos.shape[:2], bool))
    h.twin = ParticipantTrace(pos + np.array([0.0, 0.35]), h.participants.velocities, h.participants.active)
    box = np.array([[0, 0], [20, 0], [20, 1.8], [0, 1.8]], dtype=float)
    walls = StaticMap(segments=np.stack([box, np.roll(box, -1, axis=0)], axis=1), discs=np.zeros((0, 3)),
                      polygons=(np.array([[7.0, 0.0], [8.4, 0.0], [8.4, 0.75], [7.0, 0.75]]),))
    return h, walls


def test_crowded_yield_labels_do_not_overlap():
    h = crowded_history()
    fig = episode_figure(h, make_map(), bounds=(0, 0, 10, 10))
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    labels = _by_gid(fig, "yield-label")
    overflow = _by_gid(fig, "yield-overflow")
    listed = overflow[0].get_text().count("#") if overflow else 0
    assert len(_by_gid(fig, "yield-point")) == 32 and len(labels) + listed == 32
    assert len(labels) >= 20  # the greedy search finds room for most of them
    # what is drawn: the labels' background boxes, pairwise disjoint and inside the map
    boxes = [lab.get_bbox_patch().get_window_extent(renderer) for lab in labels]
    assert _boxes_overlap(boxes) == []
    frame = fig.axes[0].get_window_extent(renderer)
    assert all(frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1 for b in boxes)


def test_labels_that_find_no_room_are_left_out_and_returned():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2.0, 2.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    items = [(np.array([0.5, 0.5]), f"#{i} 1.0 m", "k") for i in range(40)]
    left = _place_labels(ax, fig.canvas.get_renderer(), items, np.zeros((0, 2)))
    placed = [t for t in ax.texts if t.get_gid() == "yield-label"]
    assert 0 < len(placed) < 40 and len(placed) + len(left) == 40
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    assert _boxes_overlap([t.get_bbox_patch().get_window_extent(renderer) for t in placed]) == []
    # deterministic: the same items land on the same spots
    ax2 = fig.add_axes(ax.get_position())
    ax2.set_xlim(0, 1)
    ax2.set_ylim(0, 1)
    _place_labels(ax2, renderer, items, np.zeros((0, 2)))
    assert [(t.get_text(), t.xyann) for t in ax2.texts] == [(t.get_text(), t.xyann) for t in placed]


def test_corridor_map_spans_the_figure_width(tmp_path):
    h, walls = corridor()
    fig = episode_figure(h, walls, bounds=(0.0, 0.0, 20.0, 1.8))
    ax_map = fig.axes[0]
    assert ax_map.get_position().width >= 0.7  # of the figure's width (was about 0.4)
    w, hgt = fig.get_size_inches()
    assert w / hgt >= 2.0  # a wide, short figure
    (x0, x1), (y0, y1) = ax_map.get_xlim(), ax_map.get_ylim()
    assert x0 <= 0.0 and x1 >= 20.0 and y0 <= 0.0 and y1 >= 1.8  # the whole corridor shows
    assert x1 - x0 <= 1.3 * 21.0  # and fills the map's width, not a strip in its middle
    out = tmp_path / "corridor.png"
    fig.savefig(out, bbox_inches="tight", pad_inches=0.15)  # as plot_episode saves it
    from PIL import Image

    with Image.open(out) as im:
        assert im.width / im.height >= 2.0


def test_square_world_gets_a_square_map():
    fig = episode_figure(make_history(), make_map(), bounds=(0, 0, 10, 10))
    ax_map = fig.axes[0]
    w_in, h_in = fig.get_size_inches()
    box = ax_map.get_position()
    assert 0.85 <= (box.width * w_in) / (box.height * h_in) <= 1.15
    assert box.width >= 0.7


def test_start_markers_and_direction_arrows():
    h = make_history(collision=False, with_twin=True)
    fig = episode_figure(h, make_map(), bounds=(0, 0, 10, 10))
    starts = _by_gid(fig, "participant-start")
    assert len(starts) == 3  # one per participant (each enters once)
    assert sorted(tuple(np.round(m.get_xydata()[0], 6)) for m in starts) == \
        sorted(tuple(np.round(h.participants.positions[np.flatnonzero(h.participants.active[:, i])[0], i], 6))
               for i in range(3))
    assert len(_by_gid(fig, "participant-arrow")) >= 3
    assert len(_by_gid(fig, "robot-arrow")) >= 3  # an ~11 m path, an arrow every 3 m


def test_arrow_spans_follow_the_travel_and_skip_gaps():
    x = np.linspace(0.0, 10.0, 101)
    p = np.c_[x, np.zeros_like(x)]
    spans = _arrow_spans(p, np.ones(101, bool), spacing_m=3.0)
    heads = [p[b, 0] for _, b in spans]
    assert np.allclose(heads, [1.5, 4.5, 7.5], atol=0.11)
    assert all(p[a, 0] < p[b, 0] for a, b in spans)  # tail behind the head: points the way it went
    active = np.ones(101, bool)
    active[40:60] = False  # leaves and comes back: no arrow bridges the gap
    for a, b in _arrow_spans(p, active, spacing_m=3.0):
        assert active[a:b + 1].all()
    assert _arrow_spans(p[:3], np.ones(3, bool)) == []  # 0.2 m: too short for an arrow
