"""Redefined output (eq. 22): all weights 1 is the end-effector; H and h'' against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from controller.control.inversion import FlexibleInversion
from controller.control.weights import END_EFFECTOR, TABLE_1, RedefinitionWeights
from rigsim.errors import ConfigError


def _random_states(inv: FlexibleInversion, rng: np.random.Generator, count: int):
    m = inv.model
    for _ in range(count):
        q = m.assemble(
            rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(-1.2, 1.2), rng.normal(0.0, 0.02, m.n2 + m.n3)
        )
        yield q, m.project_velocity(q, rng.normal(0.0, 0.3, m.n))


@pytest.mark.parametrize("modes", [(1, 1), (2, 2)])
def test_all_weights_one_is_the_end_effector(rig_cfg, modes):
    inv = FlexibleInversion(rig_cfg, END_EFFECTOR, n2=modes[0], n3=modes[1])
    rng = np.random.default_rng(5)
    for q, _ in _random_states(inv, rng, 6):
        np.testing.assert_allclose(inv.output(q), inv.model.ee_pose(q), rtol=0, atol=1e-14)


def test_weights_zero_ignore_the_elastic_coordinates(rig_cfg):
    inv = FlexibleInversion(rig_cfg, RedefinitionWeights(0.0, 0.0, 0.0, 0.0))
    q = inv.model.assemble(0.05, -0.02, 0.4, np.array([0.03, 0.02]))
    q_rigid = q.copy()
    q_rigid[5:] = 0.0
    np.testing.assert_allclose(inv.output(q), inv.model.ee_pose(q_rigid), atol=1e-14)


@pytest.mark.parametrize("weights", [END_EFFECTOR, TABLE_1, RedefinitionWeights(0.3, 1.7, 0.6, 0.1)])
def test_jacobian_and_convective_term_against_finite_differences(rig_cfg, weights):
    """Central differences with h = 1e-6: truncation ~h^2 |y'''| ~ 1e-12, round-off ~1e-16/h ~ 1e-10;
    the second difference along q0 + qd t with h = 1e-4: ~h^2 + 1e-16/h^2 ~ 1e-8."""
    inv = FlexibleInversion(rig_cfg, weights, n2=2, n3=2)
    rng = np.random.default_rng(11)
    for q, qd in _random_states(inv, rng, 5):
        y, H, hdd = inv.output_and_jacobian(q, qd)
        h = 1e-6
        H_fd = np.column_stack([(inv.output(q + h * e) - inv.output(q - h * e)) / (2 * h) for e in np.eye(q.size)])
        np.testing.assert_allclose(H, H_fd, atol=1e-8)
        h2 = 1e-4
        hdd_fd = (inv.output(q + h2 * qd) - 2 * y + inv.output(q - h2 * qd)) / h2**2
        np.testing.assert_allclose(hdd, hdd_fd, atol=1e-6)


def test_weights_are_validated():
    with pytest.raises(ConfigError, match="wr3"):
        RedefinitionWeights(1.0, 1.0, 1.0, float("nan"))
    with pytest.raises(ConfigError, match="wp2"):
        RedefinitionWeights(-0.1, 1.0, 1.0, 1.0)
    with pytest.raises(ConfigError, match="4 weights"):
        RedefinitionWeights.from_sequence([1.0, 1.0])
