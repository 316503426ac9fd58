"""Flat buffers for compiled kernels (private).

A numba call pays for every argument it is given (type dispatch, ~0.1 us each); the 1 kHz paths
therefore hand their kernels a few flat float64 buffers and an int64 *layout* table, and the
kernels take zero-copy views of the named pieces. :class:`FlatBuffer` builds a buffer from named
shapes and gives Python the same views, so both sides share the memory.
"""

from __future__ import annotations

import numpy as np

from rigsim._jit import helper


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

    def set(self, name: str, value: np.ndarray | float) -> None:
        self.views[name][...] = value


@helper
def v1(buf, lay, i):
    o = lay[i, 0]
    return buf[o : o + lay[i, 2]]


@helper
def v2(buf, lay, i):
    o = lay[i, 0]
    return buf[o : o + lay[i, 2] * lay[i, 3]].reshape((lay[i, 2], lay[i, 3]))


@helper
def v3(buf, lay, i):
    o = lay[i, 0]
    return buf[o : o + lay[i, 2] * lay[i, 3] * lay[i, 4]].reshape((lay[i, 2], lay[i, 3], lay[i, 4]))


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

    def set(self, name: str, value: np.ndarray | float) -> None:
        self._fb.views[self._prefix + name][...] = value
