"""A scripted :class:`~rigsim.plant.Plant` for tests: ideal servos and the faults a rig can have.

The actuators follow each setpoint exactly, one period later (encoders = the setpoint's position,
quantised to nothing; strains zero, currents zero, no camera). The script then breaks it on
purpose, so that supervisor and loop tests need neither a simulation nor a bus:

* ``silent_after``: from that many sends on, :meth:`ScriptedPlant.receive` returns None (a lost
  rig, a stalled process);
* ``holding_after``: from that many sends on, the rig refuses setpoints and holds where it is,
  reporting ``holding`` with the reason ``"scripted"`` (as a rig that saw a jump);
* ``offset``: a constant error added to the encoders [m, m, rad] (a miscalibrated rig);
* ``silent_between`` = (n0, n1): no measurement for the sends n0 .. n1 - 1, then the rig
  reports again (a stall shorter or longer than the controller's rig timeout).

Every setpoint sent is kept in :attr:`ScriptedPlant.sent` ((n, 6): q_a, q_a') for the test to read.
"""

from __future__ import annotations

import numpy as np

from rigsim.plant import Measurement, RigStatus, Setpoint


class ScriptedPlant:
    """See the module docstring; ``period_s`` [s] is the servo period it reports time in."""

    def __init__(
        self,
        q_a: np.ndarray | None = None,
        *,
        period_s: float = 1e-3,
        silent_after: int | None = None,
        holding_after: int | None = None,
        offset: np.ndarray | None = None,
        silent_between: tuple[int, int] | None = None,
    ) -> None:
        self.period_s = period_s
        self.silent_after = silent_after
        self.silent_between = silent_between
        self.holding_after = holding_after
        self.offset = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
        self.position = np.zeros(3) if q_a is None else np.array(q_a, dtype=float)
        self._sent: list[np.ndarray] = []
        self._pending: Measurement | None = self._measure(RigStatus())
        self.closed = False

    @property
    def sent(self) -> np.ndarray:
        return np.array(self._sent).reshape(-1, 6)

    def receive(self) -> Measurement | None:
        meas, self._pending = self._pending, None
        return meas

    def send(self, setpoint: Setpoint) -> None:
        n = len(self._sent)
        self._sent.append(np.concatenate([setpoint.position, setpoint.velocity]))
        status = RigStatus()
        if self.holding_after is not None and n >= self.holding_after:
            status = RigStatus(ok=False, holding=True, reason="scripted", rejected_setpoints=n - self.holding_after + 1)
        else:
            self.position = np.array(setpoint.position, dtype=float)
        silent = self.silent_after is not None and n >= self.silent_after
        if self.silent_between is not None:
            silent = silent or self.silent_between[0] <= n < self.silent_between[1]
        self._pending = None if silent else self._measure(status)

    def close(self) -> None:
        self.closed = True

    def _measure(self, status: RigStatus) -> Measurement:
        enc = np.concatenate([self.position + self.offset, [0.0]])
        return Measurement(len(self._sent) * self.period_s, enc, np.zeros(2), np.zeros(3), None, status)
