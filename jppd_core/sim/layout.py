"""Static geometry of a scenario: the world's walls and props as a ``StaticMap`` (world frame)."""

from __future__ import annotations

import numpy as np

from jppd_core import config
from jppd_core.types import StaticMap


def box_vertices(lo: tuple[float, float], hi: tuple[float, float]) -> np.ndarray:
    """(4, 2) counter-clockwise corners of an axis-aligned box [m]."""
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]], dtype=float)


def build_static_map(world: config.World) -> StaticMap:
    """Walls (boundary + inner) as segments, disc props, polygon and box props as polygons."""
    w, h = world.size
    segments = [list(map(list, s)) for s in world.walls]
    if world.boundary_walls:
        c = box_vertices((0.0, 0.0), (w, h))
        segments += [[c[i].tolist(), c[(i + 1) % 4].tolist()] for i in range(4)]
    discs, polygons = [], []
    for prop in world.props:
        if isinstance(prop, config.DiscProp):
            discs.append([prop.center[0], prop.center[1], prop.radius])
        elif isinstance(prop, config.BoxProp):
            polygons.append(box_vertices(prop.min, prop.max))
        else:
            polygons.append(np.array(prop.vertices, dtype=float))
    return StaticMap(
        segments=np.array(segments, dtype=float).reshape(-1, 2, 2),
        discs=np.array(discs, dtype=float).reshape(-1, 3),
        polygons=tuple(polygons),
    )


def disc_polygon(cx: float, cy: float, r: float, sides: int = 12) -> np.ndarray:
    """(sides, 2) a polygon circumscribing a disc (so avoiding it avoids the disc)."""
    a = np.arange(sides) * 2 * np.pi / sides
    rr = r / np.cos(np.pi / sides)
    return np.stack([cx + rr * np.cos(a), cy + rr * np.sin(a)], axis=1)


def obstacle_segments(static_map: StaticMap) -> np.ndarray:
    """(S, 2, 2) every static edge, disc props approximated by circumscribed 12-gons."""
    parts = [static_map.all_segments()]
    for cx, cy, r in static_map.discs:
        p = disc_polygon(cx, cy, r)
        parts.append(np.stack([p, np.roll(p, -1, axis=0)], axis=1))
    return np.concatenate(parts, axis=0)
