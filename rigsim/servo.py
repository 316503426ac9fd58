"""Cascade servo loop of one actuator (docs/rig.md), discrete at the servo rate.

Per actuator k, every period T, from the quantised encoder position q_m and the velocity
estimate v_m (backward difference of the encoder, as a drive computes it, smoothed by a
first-order low-pass at ``velocity_filter_hz``: v_m += c (dq_m/T - v_m), c = 1 - exp(-2 pi f T)):

    v_cmd = v_d + kp (q_d - q_m)                              P on position
    e     = v_cmd - v_m
    i     = clip(kv e + ki I, -i_max, i_max)                  PI on velocity -> current [A]
    I    += e T   only while kv e + ki (I + e T) is not saturated   (anti-windup: clamping)

The force or torque is motor_constant * i, held over the period (zero-order hold).
"""

from __future__ import annotations

import numpy as np

from rigsim.config import RigConfig
from rigsim.numerics.jit import kernel

# gains layout per actuator row
G_KP, G_KV, G_KI, G_IMAX, G_KM, G_VFILT = 0, 1, 2, 3, 4, 5


def servo_gains(cfg: RigConfig) -> np.ndarray:
    """(3, 6) rows a, b, gamma: kp [1/s], kv [A s/unit], ki [A/unit], i_max [A], km [N/A or N m/A],
    velocity-filter coefficient c [-] for the servo period."""
    a, b, g = cfg.actuators.a, cfg.actuators.b, cfg.actuators.gamma
    period = cfg.servo_period_s

    def coef(f_hz: float) -> float:
        return float(1.0 - np.exp(-2.0 * np.pi * f_hz * period))

    return np.array(
        [
            [
                a.kp_per_s,
                a.kv_a_s_per_m,
                a.ki_a_per_m,
                a.current_max_a,
                a.motor_constant_n_per_a,
                coef(a.velocity_filter_hz),
            ],
            [
                b.kp_per_s,
                b.kv_a_s_per_m,
                b.ki_a_per_m,
                b.current_max_a,
                b.motor_constant_n_per_a,
                coef(b.velocity_filter_hz),
            ],
            [
                g.kp_per_s,
                g.kv_a_s_per_rad,
                g.ki_a_per_rad,
                g.current_max_a,
                g.motor_constant_nm_per_a,
                coef(g.velocity_filter_hz),
            ],
        ]
    )


@kernel
def servo_update(q_m, v_m, q_d, v_d, gains, integ, period, current):
    """One servo period for the three actuators; updates ``integ`` and writes ``current`` [A]."""
    for k in range(3):
        kp = gains[k, G_KP]
        kv = gains[k, G_KV]
        ki = gains[k, G_KI]
        imax = gains[k, G_IMAX]
        e = v_d[k] + kp * (q_d[k] - q_m[k]) - v_m[k]
        trial = kv * e + ki * (integ[k] + e * period)
        if -imax <= trial <= imax:
            integ[k] += e * period
        i = kv * e + ki * integ[k]
        if i > imax:
            i = imax
        elif i < -imax:
            i = -imax
        current[k] = i
