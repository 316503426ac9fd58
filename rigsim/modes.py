"""Eigenmodes of the flexible links and their shape integrals for the multibody model.

Link 2 (chord frame, x from B towards the motor): beam on x in [-l21, l22], deflection held at
zero at O2 (x = -l21) and at B (x = 0); what it carries at the motor point -- stator, rotor,
link 3 taken rigid and collinear, gripper -- is one rigid body clamped to the tip node.
Link 3 (tangent frame, x from the motor): cantilever clamped at x = 0 with the gripper (mass and
rotary inertia) at its tip. Each mode is scaled to tip deflection +1, so the first elastic
coordinate of link 2 is the motor-point deflection [m] and that of link 3 the gripper deflection
[m]; phi and psi denote a mode's tip deflection and tip slope.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from rigsim import fem
from rigsim.config import RigConfig
from rigsim.errors import RigError

# A higher mode whose tip barely moves cannot be scaled to tip deflection 1; it is then scaled
# to unit maximum deflection instead (and says so in ``scaled_by_tip``).
_TIP_SCALING_MIN = 0.05


@dataclass(frozen=True)
class LinkModes:
    """Retained modes of one link, in its own frame; lengths [m], masses [kg]."""

    name: str
    fe: fem.BeamFE
    omega_rad_s: np.ndarray  # (n,) eigen-angular frequencies with the link's attachments
    shapes: np.ndarray  # (n_dof, n) nodal mode vectors, scaled (see module doc)
    scaled_by_tip: tuple[bool, ...]
    tip_x_m: float
    modal_mass_kg: np.ndarray  # (n,) generalized masses incl. attachments (for damping)
    stiffness: np.ndarray  # (n, n) = Phi^T K Phi  [N/m]
    damping: np.ndarray  # (n, n) modal damping 2 zeta omega m_j  [N s/m]

    @property
    def n(self) -> int:
        return self.shapes.shape[1]

    @property
    def freqs_hz(self) -> np.ndarray:
        return self.omega_rad_s / (2 * np.pi)

    def shape_at(self, x: np.ndarray | float) -> np.ndarray:
        """(3, len(x), n): deflection, slope, curvature of each mode at ``x`` [m]."""
        return fem.interpolate(self.fe, self.shapes, x)

    @property
    def tip_deflection(self) -> np.ndarray:
        """phi: each mode's deflection at the link tip (1 for tip-scaled modes)."""
        return self.shape_at(self.tip_x_m)[0, 0]

    @property
    def tip_slope(self) -> np.ndarray:
        """psi: each mode's slope at the link tip [rad per unit coordinate]."""
        return self.shape_at(self.tip_x_m)[1, 0]

    def gram(self, point_masses: list[tuple[float, float]]) -> np.ndarray:
        """Mass-weighted Gram matrix of the basis [1, x, phi_1 .. phi_n] over the link.

        G_kl = integral of mu N_k N_l dx (exact, from the consistent FE mass matrix, since 1 and
        x are Hermite-exact) plus m N_k(x_p) N_l(x_p) for each ``(x_p, m)`` point mass.
        """
        basis = np.column_stack([fem.nodal_of_polynomial(self.fe, 0), fem.nodal_of_polynomial(self.fe, 1), self.shapes])
        G = basis.T @ self.fe.mass @ basis
        for x_p, m in point_masses:
            vals = np.concatenate([[1.0, x_p], self.shape_at(x_p)[0, 0]])
            G += m * np.outer(vals, vals)
        return 0.5 * (G + G.T)


def _section(cfg: RigConfig, name: str) -> tuple[float, float]:
    """(EI [N m^2], mu [kg/m]) of a link part from its sheet thickness and material."""
    sec = getattr(cfg.links, name)
    h = cfg.material.sheet_height_m
    inertia = h * sec.thickness_m**3 / 12.0
    return sec.youngs_modulus_pa * inertia, cfg.material.density_kg_m3 * h * sec.thickness_m


def link_mass(cfg: RigConfig, name: str, length_m: float) -> float:
    """Mass [kg] of a link part of the given length."""
    return _section(cfg, name)[1] * length_m


def link2_fe(cfg: RigConfig) -> fem.BeamFE:
    g = cfg.geometry
    ei21, mu21 = _section(cfg, "link21")
    ei22, mu22 = _section(cfg, "link22")
    return fem.assemble(
        [
            fem.BeamSegment(g.link21_length_m, ei21, mu21, cfg.links.link21.elements),
            fem.BeamSegment(g.link22_length_m, ei22, mu22, cfg.links.link22.elements),
        ],
        x_start=-g.link21_length_m,
    )


def link3_fe(cfg: RigConfig) -> fem.BeamFE:
    ei3, mu3 = _section(cfg, "link3")
    return fem.assemble([fem.BeamSegment(cfg.geometry.link3_length_m, ei3, mu3, cfg.links.link3.elements)])


def link2_tip_body(cfg: RigConfig) -> np.ndarray:
    """Rigid body on link 2's tip for its modes: stator, rotor, link 3 rigid and collinear, gripper."""
    m = cfg.masses
    l3 = cfg.geometry.link3_length_m
    m3 = link_mass(cfg, "link3", l3)
    mass = m.motor_stator_kg + m3 + m.gripper_kg
    first = m3 * l3 / 2 + m.gripper_kg * l3
    inertia = m.motor_rotor_kgm2 + m3 * l3**2 / 3 + m.gripper_kg * l3**2 + m.gripper_kgm2
    return fem.rigid_body_mass(mass, first, inertia)


def _scale_modes(fe: fem.BeamFE, vec: np.ndarray, tip_x: float) -> tuple[np.ndarray, tuple[bool, ...]]:
    tip = fem.interpolate(fe, vec, tip_x)[0, 0]
    peak = np.max(np.abs(fem.interpolate(fe, vec, fe.x_nodes)[0]), axis=0)
    out = vec.copy()
    by_tip = []
    for j in range(vec.shape[1]):
        if abs(tip[j]) >= _TIP_SCALING_MIN * peak[j]:
            out[:, j] /= tip[j]
            by_tip.append(True)
        else:
            out[:, j] /= peak[j] * (1.0 if tip[j] >= 0 else -1.0)
            by_tip.append(False)
    return out, tuple(by_tip)


def _link_modes(
    name: str, cfg: RigConfig, fe: fem.BeamFE, M_att: np.ndarray, fixed: list[int], tip_x: float, n: int
) -> LinkModes:
    if n < 1:
        raise RigError(f"{name}: need at least one mode, got {n}")
    omega, vec = fem.eigenmodes(fe.stiffness, M_att, fixed, n)
    shapes, by_tip = _scale_modes(fe, vec, tip_x)
    modal_mass = np.einsum("ij,ik,kj->j", shapes, M_att, shapes)
    K = shapes.T @ fe.stiffness @ shapes
    zeta = cfg.modes.damping_ratio
    D = np.diag(2.0 * zeta * omega * modal_mass)
    modes = LinkModes(name, fe, omega, shapes, by_tip, tip_x, modal_mass, 0.5 * (K + K.T), D)
    # shared by every model built from the same description (cached below): read-only
    for arr in (fe.x_nodes, fe.ei, fe.mu, fe.stiffness, fe.mass, omega, shapes, modal_mass, modes.stiffness, D):
        arr.flags.writeable = False
    return modes


# The modal analysis (a full generalized eigensolve per link, tens of ms) is a pure function of
# the rig description, which is frozen and hashable: every controller and simulator model of one
# process shares it (scenario runs, tests, the mode switch of the controller).
@lru_cache(maxsize=32)
def link2_modes(cfg: RigConfig, n: int) -> LinkModes:
    """First ``n`` modes of link 2 in its chord frame, with the motor-point body attached."""
    fe = link2_fe(cfg)
    tip = cfg.geometry.link22_length_m
    M_att = fem.with_body(fe.mass, fe.node_at(tip), link2_tip_body(cfg))
    fixed = [2 * fe.node_at(-cfg.geometry.link21_length_m), 2 * fe.node_at(0.0)]
    return _link_modes("link2", cfg, fe, M_att, fixed, tip, n)


@lru_cache(maxsize=32)
def link3_modes(cfg: RigConfig, n: int) -> LinkModes:
    """First ``n`` modes of link 3 in its tangent frame, clamped at the motor, gripper at the tip."""
    fe = link3_fe(cfg)
    tip = cfg.geometry.link3_length_m
    body = fem.rigid_body_mass(cfg.masses.gripper_kg, 0.0, cfg.masses.gripper_kgm2)
    M_att = fem.with_body(fe.mass, fe.node_at(tip), body)
    return _link_modes("link3", cfg, fe, M_att, [0, 1], tip, n)


def locked_robot_fe_hz(cfg: RigConfig, n: int) -> np.ndarray:
    """First ``n`` frequencies [Hz] of links 2 and 3 as *one* FE beam, actuators locked, gamma = 0.

    With a, b locked and the links inextensible, O2 and B are fixed points and link 3 continues
    link 2's axis: one straight beam from O2 to the gripper, pinned at O2 and B, with the stator
    and rotor at the motor node and the gripper at the tip. The reference the modal truncation
    of the multibody model is checked against.
    """
    g = cfg.geometry
    ei21, mu21 = _section(cfg, "link21")
    ei22, mu22 = _section(cfg, "link22")
    ei3, mu3 = _section(cfg, "link3")
    fe = fem.assemble(
        [
            fem.BeamSegment(g.link21_length_m, ei21, mu21, cfg.links.link21.elements),
            fem.BeamSegment(g.link22_length_m, ei22, mu22, cfg.links.link22.elements),
            fem.BeamSegment(g.link3_length_m, ei3, mu3, cfg.links.link3.elements),
        ],
        x_start=-g.link21_length_m,
    )
    m = cfg.masses
    M = fem.with_body(
        fe.mass, fe.node_at(g.link22_length_m), fem.rigid_body_mass(m.motor_stator_kg, 0.0, m.motor_rotor_kgm2)
    )
    M = fem.with_body(
        M, fe.node_at(g.link22_length_m + g.link3_length_m), fem.rigid_body_mass(m.gripper_kg, 0.0, m.gripper_kgm2)
    )
    fixed = [2 * fe.node_at(-g.link21_length_m), 2 * fe.node_at(0.0)]
    omega, _ = fem.eigenmodes(fe.stiffness, M, fixed, n)
    return omega / (2 * np.pi)
