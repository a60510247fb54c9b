"""pymunk's per-substep calls (batched body read and write, space step) without their wrappers.

Each control cycle makes 20-30 of these calls (robot run and twin, 10 substeps each), and
pymunk's Python wrappers (``pymunk.batch.get_space_bodies`` / ``set_space_bodies``,
``Space.step``) cost 8-10 us a call on the development VM against about 1 us of C work: they
rebuild a ``pmBatchedData`` struct per call and walk empty add / remove queues per step. Here
the struct is built once per (buffer, fields) and the same C functions are called with the same
arguments, so the physics is bit for bit what the wrappers give. The internals this relies on
are checked at import; without them every call goes through the wrappers.
"""

from __future__ import annotations

import pymunk
import pymunk.batch

try:
    from pymunk._chipmunk import ffi as _ffi
    from pymunk._chipmunk import lib as _lib

    _probe = pymunk.Space()
    DIRECT = all(hasattr(_probe, a) for a in ("_space", "_locked", "_bodies_to_check", "_add_later",
                                              "_remove_later", "_post_step_callbacks", "_removed_shapes",
                                              "threaded")) \
        and hasattr(pymunk.batch.Buffer(), "_float_arr") and hasattr(_lib, "pmSpaceBodyGetIteratorFuncBatched")
    del _probe
except (ImportError, AttributeError):
    DIRECT = False


class BatchCall:
    """``pymunk.batch.get_space_bodies`` (``write`` False) or ``set_space_bodies`` (True) of one
    buffer and field set, prepared once."""

    def __init__(self, buffer: pymunk.batch.Buffer, fields: pymunk.batch.BodyFields, write: bool):
        self.buffer, self.fields, self.write = buffer, fields, write
        if DIRECT:
            self._data = _ffi.new("pmBatchedData *")
            self._data.fields = fields.value
            self._data.floatArray = buffer._float_arr
            self._data.intArray = buffer._int_arr
            name = "pmSpaceBodySetIteratorFuncBatched" if write else "pmSpaceBodyGetIteratorFuncBatched"
            self._fn = _ffi.addressof(_lib, name)

    def __call__(self, space: pymunk.Space) -> None:
        if not DIRECT:
            call = pymunk.batch.set_space_bodies if self.write else pymunk.batch.get_space_bodies
            call(space, self.fields, self.buffer)
        elif self.write:  # set_space_bodies reads the records from the start of the array
            floats = self.buffer._float_arr
            num = floats.num
            floats.num = 0
            _lib.cpSpaceEachBody(space._space, self._fn, self._data)
            floats.num = num
        else:  # get_space_bodies appends (the caller clears the buffer first)
            _lib.cpSpaceEachBody(space._space, self._fn, self._data)


def step(space: pymunk.Space, dt: float) -> None:
    """``space.step(dt)``. The wrapper is used when it has work besides ``cpSpaceStep``: bodies
    added since the last step (it checks their mass), threaded spaces. The world's collision
    callbacks only count contacts, so nothing is queued during a step; should one queue an
    addition, removal or post-step callback, that is an error here rather than a silent drop."""
    if not DIRECT or space._bodies_to_check or space.threaded:
        space.step(dt)
        return
    space._locked = True
    try:
        _lib.cpSpaceStep(space._space, dt)
        space._removed_shapes.clear()
    finally:
        space._locked = False
    if space._add_later or space._remove_later or space._post_step_callbacks:
        raise RuntimeError("space_calls.step: a collision callback queued work for after the step; "
                           "use Space.step for such spaces")
