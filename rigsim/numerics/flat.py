"""Flat buffers for compiled kernels (private).

A numba call pays for every argument it is given (type dispatch, ~0.1 us each); the 1 kHz paths
therefore hand their kernels a few flat float64 buffers and an int64 *layout* table, and the
kernels take zero-copy views of the named pieces. :class:`FlatBuffer` builds a buffer from named
shapes and gives Python the same views, so both sides share the memory.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba.core import cgutils, types
from numba.core.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from rigsim.numerics.jit import helper


class FlatBuffer:
    """Named float64 arrays of fixed shapes packed in one contiguous buffer.

    ``layout`` rows are (offset, ndim, dim0, dim1, dim2); ``index[name]`` is the row of ``name``.
    """

    def __init__(self, shapes: list[tuple[str, tuple[int, ...]]]) -> None:
        rows = []
        offset = 0
        self.index: dict[str, int] = {}
        for i, (name, shape) in enumerate(shapes):
            if not 1 <= len(shape) <= 3:
                raise ValueError(f"{name}: 1 to 3 dimensions, got {shape}")
            dims = list(shape) + [1] * (3 - len(shape))
            rows.append([offset, len(shape), *dims])
            self.index[name] = i
            offset += int(np.prod(shape))
        self.layout = np.array(rows, dtype=np.int64).reshape(-1, 5)
        self.buf = np.zeros(max(offset, 1))
        self.views: dict[str, np.ndarray] = {}
        for name, shape in shapes:
            row = self.layout[self.index[name]]
            o = int(row[0])
            self.views[name] = self.buf[o : o + int(np.prod(shape))].reshape(shape)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.views[name]

    def set(self, name: str, value: npt.ArrayLike) -> None:
        self.views[name][...] = value


@intrinsic
def _view(typingctx, buf, offset, shape):
    """The C-contiguous array of ``shape`` (a tuple of ints) over a 1-D C-contiguous ``buf``
    from element ``offset`` on, built directly. ``buf[o:o + size].reshape(shape)`` gives the same
    array but calls numba's C reshape helper (measured: ~15 ns a view, ~25 views a kernel call).
    No bounds check: :func:`v2`/:func:`v3` make it."""
    if not (
        isinstance(buf, types.Array)
        and buf.ndim == 1
        and buf.layout == "C"
        and isinstance(offset, types.Integer)
        and isinstance(shape, types.UniTuple)
        and isinstance(shape.dtype, types.Integer)
    ):
        return None
    nd = shape.count
    retty = types.Array(buf.dtype, nd, "C")

    def codegen(context, builder, sig, args):
        src = make_array(sig.args[0])(context, builder, args[0])
        intp = types.intp
        off = context.cast(builder, args[1], sig.args[1], intp)
        dims = [context.cast(builder, d, shape.dtype, intp) for d in cgutils.unpack_tuple(builder, args[2], nd)]
        itemsize = context.get_constant(intp, context.get_abi_sizeof(context.get_data_type(buf.dtype)))
        strides = [itemsize] * nd
        for d in range(nd - 2, -1, -1):
            strides[d] = builder.mul(strides[d + 1], dims[d + 1])
        out = make_array(retty)(context, builder)
        populate_array(
            out,
            data=builder.gep(src.data, [off]),
            shape=dims,
            strides=strides,
            itemsize=itemsize,
            meminfo=src.meminfo,
            parent=src.parent,
        )
        return out._getvalue()

    return retty(buf, offset, shape), codegen


@helper
def v1(buf, lay, i):
    o = lay[i, 0]
    return buf[o : o + lay[i, 2]]


@helper
def v2(buf, lay, i):
    o = lay[i, 0]
    if o + lay[i, 2] * lay[i, 3] > buf.shape[0]:
        raise IndexError("flat buffer: a view beyond the buffer")
    # jitted code calls an intrinsic without its typing context: numba's type hints expect it
    return _view(buf, o, (lay[i, 2], lay[i, 3]))  # type: ignore[call-arg]


@helper
def v3(buf, lay, i):
    o = lay[i, 0]
    if o + lay[i, 2] * lay[i, 3] * lay[i, 4] > buf.shape[0]:
        raise IndexError("flat buffer: a view beyond the buffer")
    return _view(buf, o, (lay[i, 2], lay[i, 3], lay[i, 4]))  # type: ignore[call-arg]  # as in v2


class Arena:
    """Several named groups of buffers in *one* :class:`FlatBuffer`, so that a kernel taking
    many of them needs just (buf, layout): group g's rows are ``layout[start:start + count]``.
    """

    def __init__(self, groups: list[tuple[str, list[tuple[str, tuple[int, ...]]]]]) -> None:
        shapes = [(f"{g}.{name}", shape) for g, rows in groups for name, shape in rows]
        self.fb = FlatBuffer(shapes)
        self.rows: dict[str, tuple[int, int]] = {}
        start = 0
        for g, rows in groups:
            self.rows[g] = (start, len(rows))
            start += len(rows)
        self.buf = self.fb.buf
        self.layout = self.fb.layout

    def group(self, name: str) -> GroupView:
        return GroupView(self, name)


class GroupView:
    """The buffers of one :class:`Arena` group by name (views into the arena's memory)."""

    def __init__(self, arena: Arena, group: str) -> None:
        self._fb = arena.fb
        self._prefix = group + "."
        start, count = arena.rows[group]
        self.buf = arena.buf
        self.layout = arena.layout[start : start + count]

    def __getitem__(self, name: str) -> np.ndarray:
        return self._fb.views[self._prefix + name]

    def set(self, name: str, value: npt.ArrayLike) -> None:
        self._fb.views[self._prefix + name][...] = value
