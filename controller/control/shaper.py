"""Input shaping of the shaped command for the flexible inversion's internal dynamics.

The flexible inversion (eq. 21) makes the model's redefined output follow y_d exactly; what is
left free are its internal (zero) dynamics, on this rig two lightly damped modes (at rest, by
``flexteleop zero-dynamics``: 4.95 Hz with damping ratio 0.026 and 9.9 Hz with 0.061, the same
within 2 % over the workspace). y_d'' drives them and they answer with actuator motion: slider a
swings by 1.4 m/s per m/s^2 of x'' at the middle pose and by 4.8 at c = a - b = 0.139 m, near the
stretched links (measured, bench/README.md). A command whose acceleration keeps
switching (a rate limit following a moving target, a braking curve taking over) pumps them at
resonance: measured, a weaving operator rang slider a past the limit checker's 1 m/s while the
stage's rigid mapping asked 0.2 m/s.

A zero-vibration (ZV) shaper per mode (Singer and Seering 1990) removes what excites it: the
command is replaced by A_1 u(t) + A_2 u(t - T), A_1 = 1 / (1 + K), A_2 = K / (1 + K),
K = exp(-zeta pi / sqrt(1 - zeta^2)), T half the damped period; for both modes the two are
cascaded (four impulses, 152 ms here). Then the shaped command has no part at either mode of the
linearised zero dynamics (test: the inversion driven by a rate-limited reversal, shaped and not).

Why it is safe, like the 30 Hz filter after it: the impulses are positive and sum to 1, so every
output is a convex combination of commands the stage produced and every change a convex
combination of their changes: neither a speed nor an acceleration bound of the stage is exceeded.
The stage's position bounds count what the shaper still holds (:func:`shaper_pending`): every
command reaches y_d whole, only later. The price is latency: the command reaches y_d up to the
shaper's length later (a ZV shaper's delay is half a period per mode). The rigid inversion has no
internal dynamics: its shaper is the identity (one impulse of 1 at 0).

prm (SHP_SIZE,): the number of impulses, their delays [periods, as floats] and amplitudes [-].
ring (RING, 3): the last RING commands [m/s, m/s, rad/s]; state (1,): the slot of the next one.
"""

from __future__ import annotations

import math

import numpy as np

from rigsim.numerics.jit import helper, kernel

MAX_IMPULSES = 4  # two modes, two impulses each
SHP_N, SHP_DELAY, SHP_AMP, SHP_SIZE = 0, 1, 1 + MAX_IMPULSES, 1 + 2 * MAX_IMPULSES
RING = 512  # periods: the longest shaper it can hold (0.51 s at 1 kHz, a mode down to ~2 Hz each)


@kernel
def shape_command(ring, prm, state, v, apply):
    """Store ``v`` (3,) and, if ``apply``, replace it in place by the shaper's output this period
    (off, the ring still records, so that switching it on later starts from the true history)."""
    head = int(state[0])
    for d in range(3):
        ring[head, d] = v[d]
    state[0] = (head + 1) % RING
    if not apply:
        return
    n = int(prm[SHP_N])
    for d in range(3):
        acc = 0.0
        for j in range(n):
            acc += prm[SHP_AMP + j] * ring[(head - int(prm[SHP_DELAY + j])) % RING, d]
        v[d] = acc


@helper
def shaper_pending(ring, prm, state, dt, pend):
    """``pend`` (3,) = the travel [m, m, rad] the shaper still holds: dt sum_j A_j times the
    commands it stored that impulse j has not emitted yet (the last d_j), before this period's."""
    head = int(state[0])
    n = int(prm[SHP_N])
    for d in range(3):
        pend[d] = 0.0
    for j in range(n):
        a, delay = prm[SHP_AMP + j], int(prm[SHP_DELAY + j])
        for m in range(1, delay + 1):
            slot = (head - m) % RING
            for d in range(3):
                pend[d] += dt * a * ring[slot, d]


def zv_impulses(frequency_hz: float, damping: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The ZV shaper (module doc) of one mode: delays [periods] (0 and half the damped period,
    rounded to a period) and amplitudes. Raises ValueError for a mode it cannot shape (not
    oscillatory, or |zeta| >= 1)."""
    if not (frequency_hz > 0 and math.isfinite(frequency_hz) and abs(damping) < 1.0 and dt_s > 0):
        raise ValueError(f"no ZV shaper for a mode at {frequency_hz} Hz with damping ratio {damping}")
    k = math.exp(-damping * math.pi / math.sqrt(1.0 - damping * damping))
    half = 0.5 / (frequency_hz * math.sqrt(1.0 - damping * damping))  # half the damped period [s]
    return np.array([0.0, float(round(half / dt_s))]), np.array([1.0 / (1.0 + k), k / (1.0 + k)])


def shaper_row(modes: list[tuple[float, float]], dt_s: float) -> np.ndarray:
    """The ``prm`` row cascading one ZV shaper per mode (frequency [Hz], damping ratio [-]); no
    modes: the identity. Raises ValueError if the modes need more than MAX_IMPULSES impulses or a
    delay beyond the ring."""
    delays, amps = np.zeros(1), np.ones(1)
    for f, z in modes:
        dj, aj = zv_impulses(f, z, dt_s)
        delays = (delays[:, None] + dj[None, :]).ravel()
        amps = (amps[:, None] * aj[None, :]).ravel()
    if delays.size > MAX_IMPULSES or delays.max() >= RING:
        raise ValueError(f"the modes {modes} need {delays.size} impulses up to {delays.max():.0f} periods "
                         f"(at most {MAX_IMPULSES}, below {RING})")  # fmt: skip
    row = np.zeros(SHP_SIZE)
    row[SHP_N] = delays.size
    row[SHP_DELAY : SHP_DELAY + delays.size] = delays
    row[SHP_AMP : SHP_AMP + amps.size] = amps
    return row


def modes_of(eigenvalues: np.ndarray) -> list[tuple[float, float]]:
    """(frequency [Hz], damping ratio) of the oscillatory eigenvalues [1/s] (one per pair)."""
    return [(abs(z) / (2 * math.pi), -z.real / abs(z)) for z in np.asarray(eigenvalues) if z.imag > 0]
