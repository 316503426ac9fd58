"""The signal chain's linear filters (docs/algorithms.md) as small exact state-space blocks.

- :class:`LowPass2`: critically damped second-order low-pass, H(s) = w0^2 / (s + w0)^2, applied
  per channel; ``cutoff_hz`` is its -3 dB frequency (w0 = 2 pi f_c / sqrt(sqrt(2) - 1)). The
  output's time derivative is read exactly from the state (y' = x2), which is how y_d'' comes
  out of the 30 Hz filter. Used at 1.4 Hz (gamepad), 30 Hz (y_d'') and 12 Hz (critical distance).
- :class:`ReturnHighPass`: eq. (15), x' = a_f x + u, y = a_f x + u (a_f < 0), per channel.

Both are discretised exactly for an input held over the step (zero-order hold): x_{k+1} =
Ad x_k + Bd u_k with Ad = exp(A dt). A filter is a pure function of (state, input, dt).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from rigsim.errors import ConfigError
from rigsim.numerics.jit import helper, kernel

_CRIT_DAMPED_3DB = float(np.sqrt(np.sqrt(2.0) - 1.0))  # |H(j w)| = 1/sqrt 2 at w = 0.6436 w0


def _zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n = A.shape[0]
    big = np.zeros((n + B.shape[1], n + B.shape[1]))
    big[:n, :n] = A * dt
    big[:n, n:] = B * dt
    e = scipy.linalg.expm(big)
    return e[:n, :n], e[:n, n:]


@helper
def lowpass2_update(Ad, Bd, x, c, u):
    """One step of channel c: (x[0, c], x[1, c]) <- Ad (x[0, c], x[1, c]) + Bd u, in place, for
    the input u held over the step (x may have more rows; only rows 0-1 are the state)."""
    x0 = x[0, c]
    x1 = x[1, c]
    x[0, c] = Ad[0, 0] * x0 + Ad[0, 1] * x1 + Bd[0] * u
    x[1, c] = Ad[1, 0] * x0 + Ad[1, 1] * x1 + Bd[1] * u


@kernel
def _lowpass2_step(Ad, Bd, x, u):
    """x <- Ad x + Bd u per channel (x: (2, channels)), in place."""
    for c in range(x.shape[1]):
        lowpass2_update(Ad, Bd, x, c, u[c])


@kernel
def return_step(a_f, ad, bd, x, u, y):
    """Eq. (15) per channel: y = a_f x + u now, then x <- ad x + bd u (in place)."""
    for c in range(x.shape[0]):
        y[c] = a_f * x[c] + u[c]
        x[c] = ad * x[c] + bd * u[c]


class LowPass2:
    """Critically damped 2nd-order low-pass on ``channels`` signals (module doc)."""

    def __init__(self, cutoff_hz: float, dt: float, channels: int = 3) -> None:
        if not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ConfigError("cutoff_hz", f"must be a positive finite frequency, got {cutoff_hz!r}")
        if cutoff_hz >= 0.5 / dt:
            raise ConfigError("cutoff_hz", f"{cutoff_hz!r} Hz is at or above the Nyquist frequency {0.5 / dt:g} Hz")
        self.cutoff_hz = cutoff_hz
        self._dt = dt
        w0 = 2.0 * np.pi * cutoff_hz / _CRIT_DAMPED_3DB
        self.w0 = w0  # natural frequency [rad/s]: H(s) = w0^2 / (s + w0)^2
        A = np.array([[0.0, 1.0], [-w0 * w0, -2.0 * w0]])
        B = np.array([[0.0], [w0 * w0]])
        self.Ad, Bd = _zoh(A, B, dt)
        self.Bd = np.ascontiguousarray(Bd[:, 0])
        self.x = np.zeros((2, channels))  # rows: y, y'

    def retune(self, cutoff_hz: float) -> None:
        """A new cut-off, in place (the same Ad, Bd arrays), keeping the state: output and
        derivative go on continuously."""
        new = LowPass2(cutoff_hz, self._dt, self.x.shape[1])
        self.Ad[:] = new.Ad
        self.Bd[:] = new.Bd
        self.cutoff_hz = cutoff_hz
        self.w0 = new.w0

    def reset(self, value: np.ndarray | float = 0.0) -> None:
        """At rest at ``value`` (output = value, derivative 0)."""
        self.x[0] = value
        self.x[1] = 0.0

    def step(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one step with input u (held); returns (y, y') after the step."""
        _lowpass2_step(self.Ad, self.Bd, self.x, np.asarray(u, dtype=float))
        return self.x[0].copy(), self.x[1].copy()


class ReturnHighPass:
    """Eq. (15): x' = a_f x + u, y = a_f x + u, a_f < 0 [1/s], per channel."""

    def __init__(self, a_f: float, dt: float, channels: int = 3) -> None:
        if not (np.isfinite(a_f) and a_f < 0):
            raise ConfigError("a_f", f"must be negative (a stable filter) [1/s], got {a_f!r}")
        self.a_f = a_f
        self._dt = dt
        self.ad = float(np.exp(a_f * dt))
        self.bd = float((self.ad - 1.0) / a_f)
        self.x = np.zeros(channels)

    def retune(self, a_f: float) -> None:
        """A new a_f, keeping a_f x (so the output y = a_f x + u does not jump); x in place."""
        new = ReturnHighPass(a_f, self._dt, self.x.shape[0])
        self.x *= self.a_f / a_f
        self.a_f, self.ad, self.bd = new.a_f, new.ad, new.bd

    def reset(self) -> None:
        self.x[:] = 0.0

    def step(self, u: np.ndarray) -> np.ndarray:
        """Output y_f for input u now, then advance the state over the step (in place)."""
        y = np.empty(self.x.shape[0])
        return_step(self.a_f, self.ad, self.bd, self.x, np.ascontiguousarray(u, dtype=float), y)
        return y
