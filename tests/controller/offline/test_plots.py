"""The report's plots: no sentinel distance in them (issue 27, item 8)."""

from __future__ import annotations

import numpy as np

from controller.offline.plots import NO_HAND_M, distances_for_plot


def test_no_hand_is_a_gap_not_a_point():
    d = np.array([0.3, 0.12, 1400.0, np.inf, np.nan, 0.05])
    out = distances_for_plot(d)
    assert np.array_equal(out[[0, 1, 5]], d[[0, 1, 5]])
    assert np.all(np.isnan(out[2:5]))
    assert distances_for_plot(np.array([NO_HAND_M - 1e-9]))[0] < NO_HAND_M
