"""Eigenfrequencies of the links and of the locked robot (``flexteleop modes``).

Locked robot: a, b and gamma held. The links are inextensible, so with a, b fixed the loop
fixes alpha and beta as well; only the elastic coordinates move and the linearisation about
q_e = 0 at rest is  M_ee w'' + K_e w = 0  (M_ee: the elastic block of M(q)).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg

from rigsim.config import RigConfig
from rigsim.model import N_RIGID, RobotModel
from rigsim.modes import link2_modes, link3_modes, locked_robot_fe_hz


def locked_frequencies_hz(model: RobotModel, q_a: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Eigenfrequencies [Hz] of ``model`` with the actuators locked at ``q_a`` (a, b, gamma)."""
    q = model.assemble(*q_a)
    M = model.mass_matrix(q)
    w2 = scipy.linalg.eigh(model.params.Ke, M[N_RIGID:, N_RIGID:], eigvals_only=True)
    return np.sqrt(w2) / (2 * np.pi)


def modes_report(cfg: RigConfig, n_link: int = 3) -> dict[str, Any]:
    """The figures ``flexteleop modes`` prints, lowest first, in Hz."""
    sim_model = RobotModel(cfg, cfg.modes.simulator_link2, cfg.modes.simulator_link3)
    ctrl_model = RobotModel(cfg, cfg.modes.controller_link2, cfg.modes.controller_link3)
    n_locked = sim_model.n - N_RIGID
    return {
        "link2_hz": link2_modes(cfg, n_link).freqs_hz.tolist(),
        "link3_hz": link3_modes(cfg, n_link).freqs_hz.tolist(),
        "robot_locked_hz": locked_frequencies_hz(sim_model).tolist(),
        "robot_locked_fe_hz": locked_robot_fe_hz(cfg, n_locked).tolist(),
        "controller_model_locked_hz": locked_frequencies_hz(ctrl_model).tolist(),
        "simulator_modes": [cfg.modes.simulator_link2, cfg.modes.simulator_link3],
        "controller_modes": [cfg.modes.controller_link2, cfg.modes.controller_link3],
    }


def format_modes(report: dict[str, Any]) -> str:
    """Human-readable table of :func:`modes_report`."""

    def row(name: str, values: list[float]) -> str:
        return f"  {name:<42}" + "  ".join(f"{v:8.3f}" for v in values)

    n2, n3 = report["simulator_modes"]
    c2, c3 = report["controller_modes"]
    return "\n".join(
        [
            "Eigenfrequencies [Hz], lowest first",
            row("link 2 (chord frame, with motor body)", report["link2_hz"]),
            row("link 3 (clamped, with gripper)", report["link3_hz"]),
            row(f"robot, actuators locked ({n2}+{n3} modes)", report["robot_locked_hz"]),
            row("robot, actuators locked (one FE beam)", report["robot_locked_fe_hz"]),
            row(f"controller model locked ({c2}+{c3} modes)", report["controller_model_locked_hz"]),
            "  (middle pose a = b = gamma = 0)",
        ]
    )
