"""space_calls: the per-substep pymunk calls without their wrappers give the wrappers' physics bit for bit."""

from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch
import pytest

from jppd_core.sim import space_calls

_BF = pymunk.batch.BodyFields
_READ = _BF.ANGLE | _BF.POSITION | _BF.VELOCITY | _BF.ANGULAR_VELOCITY
_WRITE = _BF.VELOCITY | _BF.ANGULAR_VELOCITY


def _space() -> pymunk.Space:
    """Eight discs in a walled box, driven into each other and the walls (contacts every step)."""
    space = pymunk.Space()
    contacts = {"n": 0}

    def count(arbiter, space, data):  # as the world's _count_contact: counts, queues nothing
        contacts["n"] += 1

    space.on_collision(1, 2, begin=count)
    walls = [((0, 0), (4, 0)), ((4, 0), (4, 4)), ((4, 4), (0, 4)), ((0, 4), (0, 0))]
    for a, b in walls:
        seg = pymunk.Segment(space.static_body, a, b, 0.0)
        seg.collision_type = 2
        space.add(seg)
    rng = np.random.default_rng(3)
    for i in range(8):
        body = pymunk.Body(60.0, float("inf"))
        body.position = tuple(rng.uniform(0.5, 3.5, 2))
        shape = pymunk.Circle(body, 0.3)
        shape.collision_type = 1
        space.add(body, shape)
    space.contacts = contacts
    return space


def _run(space: pymunk.Space, direct: bool, steps: int = 60) -> tuple[bytes, int]:
    read_buf, write_buf = pymunk.batch.Buffer(), pymunk.batch.Buffer()
    read = space_calls.BatchCall(read_buf, _READ, write=False)
    write = space_calls.BatchCall(write_buf, _WRITE, write=True)
    rng = np.random.default_rng(7)
    n = len(space.bodies) + 1  # the static body is iterated too
    raw = np.zeros((n, 3))
    write_buf.set_float_buf(raw)
    log = []
    for _ in range(steps):
        raw[:, :2] = rng.normal(0.0, 2.0, (n, 2))  # written in place: the buffer stays attached
        for _ in range(10):
            read_buf.clear()
            if direct:
                read(space)
                write(space)
                space_calls.step(space, 0.01)
            else:
                pymunk.batch.get_space_bodies(space, _READ, read_buf)
                pymunk.batch.set_space_bodies(space, _WRITE, write_buf)
                space.step(0.01)
            log.append(bytes(read_buf.float_buf()))
    return b"".join(log), space.contacts["n"]


def test_direct_calls_equal_the_wrappers_bit_for_bit():
    direct, wrapped = _run(_space(), True), _run(_space(), False)
    assert direct[1] > 0  # the bodies did touch
    assert direct == wrapped


def test_without_the_internals_the_wrappers_are_used(monkeypatch):
    wrapped = _run(_space(), False)
    monkeypatch.setattr(space_calls, "DIRECT", False)
    assert _run(_space(), True) == wrapped


def test_a_queued_removal_is_refused_not_dropped():
    space = _space()
    space.step(0.01)  # the wrapper checks the new bodies first
    body = next(iter(space.bodies))

    def remove(arbiter, space, data):
        space.remove(body, *body.shapes)

    space.on_collision(1, 2, begin=remove)
    if not space_calls.DIRECT:
        pytest.skip("pymunk without the internals space_calls uses")
    rng = np.random.default_rng(1)
    with pytest.raises(RuntimeError, match="queued"):
        for _ in range(500):
            for b in space.bodies:
                b.velocity = tuple(rng.normal(0.0, 3.0, 2))
            space_calls.step(space, 0.01)
