"""Actuator-limit braking (paper Sec. 3.1, eq. 1): a scalar factor on the desired EE velocity.

Per actuator, with q measured from its middle position,

    f(q) = 1 / (1 + exp((|q| - h) r))                                               (1)

|q| has a kink at q = 0; on |q| < delta the factor is replaced by the even cubic Hermite spline
that matches f and f' at +-delta. Evenness removes its odd terms, so it is A + B q^2 with
B = f'(delta) / (2 delta), A = f(delta) - B delta^2: value and slope agree at +-delta (C^1) and
the slope at 0 is 0. b_Pi = prod_i f_i multiplies all three EE velocity components, so the
direction of the operator's command is not distorted.
"""

from __future__ import annotations

import numpy as np

from rigsim.numerics.jit import kernel

SPLINE_FRACTION = 0.1  # delta = 0.1 h: the kink's neighbourhood, far from where braking acts


@kernel
def _sigmoid(x, h, r):
    return 1.0 / (1.0 + np.exp((x - h) * r))


@kernel
def braking_factor(q, h, r, delta):
    """f(q) of eq. (1) with the C^1 spline on |q| < delta (all arguments scalars)."""
    x = abs(q)
    if x >= delta:
        return _sigmoid(x, h, r)
    f_d = _sigmoid(delta, h, r)
    df_d = -r * f_d * (1.0 - f_d)  # d/dx of the logistic at x = delta
    B = df_d / (2.0 * delta)
    A = f_d - B * delta * delta
    return A + B * q * q


@kernel
def braking_product(q_a, h, r, delta, factors):
    """Per-actuator factors (into ``factors``) and their product b_Pi for q_a = (a, b, gamma)."""
    b = 1.0
    for k in range(3):
        factors[k] = braking_factor(q_a[k], h[k], r[k], delta[k])
        b *= factors[k]
    return b


def braking_parameters(cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(h, r, delta) arrays for a, b, gamma from the rig description."""
    a, b, g = cfg.actuators.a, cfg.actuators.b, cfg.actuators.gamma
    h = np.array([a.braking_h_m, b.braking_h_m, g.braking_h_rad])
    r = np.array([a.braking_r_per_m, b.braking_r_per_m, g.braking_r_per_rad])
    return h, r, SPLINE_FRACTION * h
