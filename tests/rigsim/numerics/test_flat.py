"""Flat buffers: the kernels' views (v1, v2, v3) are the Python views, the same memory."""

from __future__ import annotations

import numpy as np
import pytest

from rigsim.numerics.flat import FlatBuffer, v1, v2, v3
from rigsim.numerics.jit import kernel


@kernel
def _fill(buf, lay):
    a = v1(buf, lay, 0)
    b = v2(buf, lay, 1)
    c = v3(buf, lay, 2)
    for i in range(a.shape[0]):
        a[i] = i
    for i in range(b.shape[0]):
        for j in range(b.shape[1]):
            b[i, j] = 10 * i + j
    for i in range(c.shape[0]):
        for j in range(c.shape[1]):
            for k in range(c.shape[2]):
                c[i, j, k] = 100 * i + 10 * j + k
    return b.strides[0] + c.strides[0] + c.strides[1]


def test_kernel_views_write_the_python_views():
    fb = FlatBuffer([("a", (3,)), ("b", (2, 5)), ("c", (2, 3, 4))])
    strides = _fill(fb.buf, fb.layout)
    assert strides == 5 * 8 + 12 * 8 + 4 * 8
    np.testing.assert_array_equal(fb["a"], np.arange(3.0))
    np.testing.assert_array_equal(fb["b"], 10 * np.arange(2)[:, None] + np.arange(5))
    i, j, k = np.indices((2, 3, 4))
    np.testing.assert_array_equal(fb["c"], 100 * i + 10 * j + k)


def test_a_view_beyond_the_buffer_is_refused():
    fb = FlatBuffer([("a", (3,)), ("b", (2, 5)), ("c", (2, 3, 4))])
    lay = fb.layout.copy()
    lay[2, 2] = 3  # c claims (3, 3, 4): past the end
    with pytest.raises(IndexError):
        _fill(fb.buf, lay)
