"""The rig as geometrically exact beams (Exudyn): the exact plant's mechanics, independent of the
FFRF model of :mod:`rigsim.model`.

Links 2 and 3 are chains of Exudyn's ``ObjectBeamGeometricallyExact2D`` -- the planar Simo-Reissner
beam: axial, shear and bending strains measured exactly for any rotation, linear interpolation of
position and cross-section angle, one-point (reduced) integration, so free of shear locking. No
small-deflection assumption, no modal truncation, no chord or tangent frame: foreshortening of a
bent link and geometric stiffening come out of the kinematics. Nodes are ``NodeRigidBody2D``
(x [m], y [m], phi [rad], displacements from the reference pose the model is built in).

The rest of docs/rig.md, as :mod:`rigsim.model` has it: slider carriages (point masses on the rail,
y held at 0), link 1 rigid (sheet mass + O2 bearing, revolute at A and O2), link 2 one beam
O2 -> B -> motor (parts 21 and 22 with their own sections; pivot at B on slider b with its
carriage and bearing), the stator as a point mass on link 2's tip node, link 3 clamped to the
rotor (rotor inertia on its base node), the revolute motor joint between link 2's tip and link 3's
base with the drive's reflected inertia on its relative rotation (1/2 J_d (phi3' - phi2')^2, a
constant mass matrix over the two nodes' rotations: the FFRF model's J_d on gamma), the gripper
(mass and rotary inertia) on link 3's tip node. Planar, no gravity.

Sections from ``assets/rig.toml`` exactly as :mod:`rigsim.modes` reads them (EI = E h t^3 / 12,
mu = rho h t); further, as a beam needs them: EA = E h t (nearly inextensible), shear stiffness
k G h t with k = 5/6 and G = E / (2 (1 + nu)), cross-section rotary inertia rho h t^3 / 12 (docs/rig.md
neglects it; here it is the physical value, 1e-7 of the link's own inertia, kept so that the
rotation coordinates carry mass). Damping: Kelvin-Voigt (strain-rate) damping on all three strains
with one factor per link, beta = 2 zeta / omega_1, which gives the first mode of each link
(:mod:`rigsim.modes`: link 2 with its tip body, link 3 as a loaded cantilever) the modal damping
ratio zeta of ``modes.damping_ratio``, and higher modes zeta omega / omega_1 (the FFRF model gives
every retained mode zeta; its truncated modes have none).

Actuation: each actuator is either *prescribed* (an index-3 coordinate constraint whose offset
follows a function of time that the caller sets per period) or *driven* by a coordinate force
(input [N or N m] held over the period, plus the rig's friction law
:func:`rigsim.dynamics._friction_force` on its velocity). Time integration: Exudyn's implicit
generalized-alpha (index 3), ``steps`` per period; :meth:`ExactRig.advance` runs one period.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rigsim.config import RigConfig
from rigsim.errors import ConfigError, PhysicsError
from rigsim.modes import link2_modes, link3_modes, link_mass

_SHEAR_CORRECTION = 5.0 / 6.0  # rectangular section
DRIVEN_STEPS = 1  # steps per period with driven actuators (the light rotor and link 2's tip: see advance)


def import_exudyn():
    """Exudyn, or a clear error naming the optional extra that installs it."""
    try:
        import exudyn
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ConfigError(
            "plant", "the exact-beam plant needs Exudyn: pip install 'flexteleop[exact]' (or make test)"
        ) from exc
    return exudyn


@dataclass(frozen=True)
class Section:
    """One uniform beam part: length [m], elements, and its section properties (SI)."""

    length_m: float
    elements: int
    ei: float  # [N m^2]
    ea: float  # [N]
    ga: float  # [N], shear correction included
    mu: float  # [kg/m]
    rho_i: float  # cross-section rotary inertia per length [kg m]
    thickness_m: float

    def damped(self, beta_s: float) -> tuple[float, float, float]:
        """(bending, axial, shear) Kelvin-Voigt damping [N m^2 s, N s, N s] for factor beta [s]."""
        return beta_s * self.ei, beta_s * self.ea, beta_s * self.ga


def section(cfg: RigConfig, name: str, length_m: float, elements: int) -> Section:
    """The beam section of link part ``name`` (link21, link22, link3) from the rig description."""
    sec = getattr(cfg.links, name)
    h, t = cfg.material.sheet_height_m, sec.thickness_m
    e = sec.youngs_modulus_pa
    g = e / (2.0 * (1.0 + cfg.material.poisson_ratio))
    rho = cfg.material.density_kg_m3
    return Section(length_m, elements, e * h * t**3 / 12.0, e * h * t, _SHEAR_CORRECTION * g * h * t, rho * h * t,
                   rho * h * t**3 / 12.0, t)


@dataclass(frozen=True)
class ExactOptions:
    """Discretisation of the exact model: elements per part, integration steps per servo period,
    generalized-alpha spectral radius at infinity, damping on/off."""

    elements_link21: int = 24
    elements_link22: int = 16
    elements_link3: int = 32
    steps_per_period: int = 0  # 0: 1 with every actuator prescribed, else DRIVEN_STEPS
    spectral_radius: float = 0.9
    damping: bool = True
    friction_substeps: int = 20  # driven actuators: model periods per servo period (friction relinearised)

    def scaled(self, factor: float) -> ExactOptions:
        """The same model with ``factor`` times the elements (for convergence studies)."""
        return ExactOptions(max(1, round(self.elements_link21 * factor)), max(1, round(self.elements_link22 * factor)),
                            max(1, round(self.elements_link3 * factor)), self.steps_per_period, self.spectral_radius,
                            self.damping, self.friction_substeps)


@dataclass(frozen=True)
class RigidPose:
    """The undeformed assembly at actuator positions (a, b, gamma): points [m], angles [rad]."""

    A: np.ndarray
    B: np.ndarray
    O2: np.ndarray
    motor: np.ndarray
    gripper: np.ndarray
    alpha: float
    beta: float
    theta3: float  # link 3's angle, beta + gamma


def rigid_pose(cfg: RigConfig, a: float, b: float, gamma: float) -> RigidPose:
    """The links straight, the loop closed in the configured elbow mode (docs/rig.md)."""
    from rigsim.model import passive_angles

    g = cfg.geometry
    alpha, beta = passive_angles(cfg, a, b)
    B = np.array([g.slider_b_offset_m + b, 0.0])
    e2 = np.array([np.cos(beta), np.sin(beta)])
    th3 = beta + gamma
    motor = B + g.link22_length_m * e2
    return RigidPose(np.array([a, 0.0]), B, B - g.link21_length_m * e2, motor,
                     motor + g.link3_length_m * np.array([np.cos(th3), np.sin(th3)]), alpha, beta, th3)


def _cross(u: np.ndarray, v: np.ndarray) -> float:
    """z of the cross product of two plane vectors: v's component along u's normal, times |u|."""
    return float(u[0] * v[1] - u[1] * v[0])


def _constant(value: float) -> Callable[[float], float]:
    return lambda t: value


ForceLaw = Callable[[float, float], float]  # (coordinate value, velocity) -> generalized force


class ExactRig:
    """The Exudyn model of the rig (module doc), built at rest in the rigid pose of ``q_a``.

    ``prescribed`` says per actuator (a, b, gamma) whether it is a constraint following
    :meth:`set_motion` or a free coordinate under :meth:`set_inputs` and friction ``fric``
    (rows a, b, gamma: coulomb, viscous, smoothing velocity, reflected drive inertia, as
    :mod:`rigsim.dynamics`; the inertia is on gamma's joint, driven or prescribed).
    """

    def __init__(self, cfg: RigConfig, q_a: np.ndarray, options: ExactOptions | None = None, *,
                 prescribed: tuple[bool, bool, bool] = (True, True, True), fric: np.ndarray | None = None,
                 period_s: float | None = None) -> None:
        self.exu = import_exudyn()
        self.cfg = cfg
        self.options = opt = options if options is not None else ExactOptions()
        self.period_s = cfg.servo_period_s if period_s is None else period_s
        self.prescribed = prescribed
        self._fric = np.array([[0.0, 0.0, 1.0, 0.0]] * 3) if fric is None else np.asarray(fric, dtype=float)
        g = cfg.geometry
        self.sec21 = section(cfg, "link21", g.link21_length_m, opt.elements_link21)
        self.sec22 = section(cfg, "link22", g.link22_length_m, opt.elements_link22)
        self.sec3 = section(cfg, "link3", g.link3_length_m, opt.elements_link3)
        zeta = cfg.modes.damping_ratio if opt.damping else 0.0
        self.beta2_s = 2.0 * zeta / float(link2_modes(cfg, 1).omega_rad_s[0])
        self.beta3_s = 2.0 * zeta / float(link3_modes(cfg, 1).omega_rad_s[0])
        self.q_a0 = np.array(q_a, dtype=float)
        self.steps = opt.steps_per_period or (1 if all(prescribed) else DRIVEN_STEPS)
        self._motion: list[Callable[[float], float]] = [_constant(float(v)) for v in self.q_a0]
        self._inputs = np.zeros(3)
        self._friction_lin = np.zeros((3, 3))  # per actuator: friction force, its slope, the velocity there
        self._drives: dict[int, int] = {}  # actuator -> its force connector
        self._build()

    # --- construction -------------------------------------------------------------------------
    def _build(self) -> None:
        exu = self.exu
        from exudyn.itemInterface import (
            MarkerBodyPosition,
            MarkerNodeCoordinate,
            MarkerNodePosition,
            NodePoint2D,
            NodePointGround,
            ObjectConnectorCoordinate,
            ObjectConnectorCoordinateSpringDamper,
            ObjectGenericODE2,
            ObjectJointRevolute2D,
            ObjectMassPoint2D,
            ObjectRigidBody2D,
        )

        cfg, m = self.cfg, self.cfg.masses
        g = cfg.geometry
        pose = rigid_pose(cfg, *self.q_a0)
        self.pose0 = pose
        self.sc = exu.SystemContainer()
        mbs = self.mbs = self.sc.AddSystem()
        ground = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        m_ground = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))

        def coord(node: int, k: int) -> int:
            return mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=node, coordinate=k))

        def pos(node: int) -> int:
            return mbs.AddMarker(MarkerNodePosition(nodeNumber=node))

        def revolute(m0: int, m1: int) -> None:
            mbs.AddObject(ObjectJointRevolute2D(markerNumbers=[m0, m1]))

        # sliders: carriages on the rail (y = 0)
        n_a = mbs.AddNode(NodePoint2D(referenceCoordinates=list(pose.A)))
        n_b = mbs.AddNode(NodePoint2D(referenceCoordinates=list(pose.B)))
        mbs.AddObject(ObjectMassPoint2D(mass=m.slider_carriage_kg, nodeNumber=n_a))
        mbs.AddObject(ObjectMassPoint2D(mass=m.slider_carriage_kg + m.bearing_b_kg, nodeNumber=n_b))
        for n in (n_a, n_b):
            mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[m_ground, coord(n, 1)]))
        # link 1: rigid, node at A, mass centre between the sheet and the O2 bearing
        l1 = g.link1_length_m
        m_rod = link_mass(cfg, "link1", l1)
        mass1 = m_rod + m.bearing_o2_kg
        n_1 = mbs.AddNode(NodeRigidBody2D_at(exu, pose.A, pose.alpha))
        body1 = mbs.AddObject(ObjectRigidBody2D(mass=mass1, inertia=m_rod * l1**2 / 3 + m.bearing_o2_kg * l1**2,
                                                centerOfMass=[(m_rod * l1 / 2 + m.bearing_o2_kg * l1) / mass1, 0.0],
                                                nodeNumber=n_1))
        revolute(pos(n_a), pos(n_1))
        # link 2: O2 -> B (part 21) -> motor (part 22)
        e2 = np.array([np.cos(pose.beta), np.sin(pose.beta)])
        xs2 = np.concatenate([np.linspace(-g.link21_length_m, 0.0, self.sec21.elements + 1),
                              np.linspace(0.0, g.link22_length_m, self.sec22.elements + 1)[1:]])
        self.nodes2 = [mbs.AddNode(NodeRigidBody2D_at(exu, pose.B + x * e2, pose.beta)) for x in xs2]
        self.x2 = xs2
        add_beams(mbs, self.nodes2[: self.sec21.elements + 1], self.sec21, self.beta2_s)
        add_beams(mbs, self.nodes2[self.sec21.elements :], self.sec22, self.beta2_s)
        o2_on_link1 = mbs.AddMarker(MarkerBodyPosition(bodyNumber=body1, localPosition=[l1, 0.0, 0.0]))
        revolute(o2_on_link1, pos(self.nodes2[0]))
        self.node_b = self.nodes2[self.sec21.elements]
        revolute(pos(n_b), pos(self.node_b))
        motor2 = self.nodes2[-1]
        mbs.AddObject(ObjectRigidBody2D(mass=m.motor_stator_kg, inertia=0.0, nodeNumber=motor2))
        # link 3: clamped to the rotor, which turns on link 2's tip (the gamma joint)
        e3 = np.array([np.cos(pose.theta3), np.sin(pose.theta3)])
        xs3 = np.linspace(0.0, g.link3_length_m, self.sec3.elements + 1)
        self.nodes3 = [mbs.AddNode(NodeRigidBody2D_at(exu, pose.motor + x * e3, pose.theta3)) for x in xs3]
        self.x3 = xs3
        add_beams(mbs, self.nodes3, self.sec3, self.beta3_s)
        revolute(pos(motor2), pos(self.nodes3[0]))
        mbs.AddObject(ObjectRigidBody2D(mass=0.0, inertia=m.motor_rotor_kgm2, nodeNumber=self.nodes3[0]))
        j_drive = float(self._fric[2, 3])  # the geared motor's rotor, on the joint's relative rotation
        if j_drive > 0.0:
            w = np.zeros(6)
            w[2], w[5] = -1.0, 1.0  # phi of link 2's tip node, phi of link 3's base node
            zero = np.zeros((6, 6))
            mbs.AddObject(ObjectGenericODE2(nodeNumbers=[motor2, self.nodes3[0]], massMatrix=j_drive * np.outer(w, w),
                                            stiffnessMatrix=zero, dampingMatrix=zero))
        mbs.AddObject(ObjectRigidBody2D(mass=m.gripper_kg, inertia=m.gripper_kgm2,
                                        nodeNumber=self.nodes3[-1]))
        # actuators: (marker 0, marker 1) with the actuator's displacement = q(marker 1) - q(marker 0)
        act_markers = [(m_ground, coord(n_a, 0)), (m_ground, coord(n_b, 0)),
                       (coord(motor2, 2), coord(self.nodes3[0], 2))]
        for k, (m0, m1) in enumerate(act_markers):
            if self.prescribed[k]:
                mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[m0, m1],
                                                        offsetUserFunction=self._offset_function(k)))
            else:
                self._drives[k] = mbs.AddObject(ObjectConnectorCoordinateSpringDamper(
                    markerNumbers=[m0, m1], springForceUserFunction=self._force_function(k)))
        self.n_a, self.n_b, self.n_1 = n_a, n_b, n_1
        mbs.Assemble()
        self._index(mbs)
        self._solver_setup()

    def _offset_function(self, k: int):
        q0 = float(self.q_a0[k])

        def offset(mbs, t, item, value):  # Exudyn's signature; the displacement from the build pose
            return self._motion[k](t) - q0

        return offset

    def _force_function(self, k: int):
        lin = self._friction_lin

        def force(mbs, t, item, displacement, velocity, stiffness, damping, offset):
            # Exudyn applies -f to marker 1's coordinate (the actuator), +f to marker 0's; the
            # force: input + friction linearised at the period's start (see set_inputs)
            return -(self._inputs[k] + lin[k, 0] - lin[k, 1] * (velocity - lin[k, 2]))

        return force

    def _index(self, mbs) -> None:
        """Indices of the coordinates read each period in the ODE2 vector."""
        self._i_a = mbs.GetNodeODE2Index(self.n_a)
        self._i_b = mbs.GetNodeODE2Index(self.n_b)
        self._i_1 = mbs.GetNodeODE2Index(self.n_1)
        self._i2 = np.array([mbs.GetNodeODE2Index(n) for n in self.nodes2])
        self._i3 = np.array([mbs.GetNodeODE2Index(n) for n in self.nodes3])
        ref = mbs.systemData.GetODE2Coordinates(configuration=self.exu.ConfigurationType.Reference)
        self._ref = np.asarray(ref)

    def _solver_setup(self) -> None:
        exu = self.exu
        s = self.settings = exu.SimulationSettings()
        ti = s.timeIntegration
        ti.numberOfSteps = self.steps
        ti.startTime = 0.0
        ti.endTime = self.period_s
        ti.verboseMode = 0
        ti.generalizedAlpha.spectralRadius = self.options.spectral_radius
        ti.generalizedAlpha.computeInitialAccelerations = True
        ti.adaptiveStep = True  # a failed Newton retries with smaller steps (a current at its limit on the rotor)
        # Newton's residual [N] has a round-off floor of ~1e-6 here (axial stiffness EA / element
        # length ~ 1e9 N/m times 1e-16 m); 1e-5 N on a node moves it by ~1e-11 m in a 1 ms step
        ti.newton.absoluteTolerance = 1e-5
        ti.newton.modifiedNewtonJacUpdatePerStep = True  # the drives change their slope (set_inputs)
        s.solution.file.write = False
        s.linearSolver.solverType = exu.LinearSolverType.EigenSparse
        s.show.computationTime = False
        s.show.statistics = False
        self.solver = exu.MainSolverImplicitSecondOrder()
        self.solver.InitializeSolver(self.mbs, s)
        self._periods = 0
        self.time_s = 0.0

    # --- stepping ---------------------------------------------------------------------------
    def set_motion(self, k: int, f: Callable[[float], float]) -> None:
        """Prescribed actuator k follows f(t) [m or rad] (t: this model's time [s])."""
        self._motion[k] = f

    def set_inputs(self, u: np.ndarray) -> None:
        """Drive forces/torque [N, N, N m] of the free actuators for the next period (held).

        The friction of the period is the rig's law (:func:`rigsim.dynamics._friction_force`)
        linearised at the actuator's velocity v0 now: f(v0) + f'(v0) (v - v0), so that the
        implicit integrator sees a linear damper (stable for any slope; Newton converges at once)
        instead of the smoothed Coulomb knee (slope F_c / v_s = 10 N m s/rad on gamma's light
        rotor, where Newton cycles). f' is the law's central difference; the error is the law's
        curvature over one period's velocity change."""
        from rigsim.dynamics import _friction_force

        self._inputs[:] = u
        _, vel = self.actuators()
        qd = np.zeros(5)
        for k, obj in self._drives.items():
            idx = (0, 1, 4)[k]
            eps = 1e-3 * self._fric[k, 2]
            qd[idx] = vel[k] + eps
            hi = _friction_force(qd, self._fric, k)
            qd[idx] = vel[k] - eps
            lo = _friction_force(qd, self._fric, k)
            qd[idx] = vel[k]
            slope = -(hi - lo) / (2 * eps)  # >= 0: friction opposes the velocity
            self._friction_lin[k] = (_friction_force(qd, self._fric, k), slope, vel[k])
            # Exudyn's Jacobian of this connector is its damping parameter: the force's slope
            self.mbs.SetObjectParameter(obj, "damping", slope)

    def advance(self) -> None:
        """One period: ``steps`` generalized-alpha steps; PhysicsError if Newton fails.

        Each period restarts the solver from the current state with the accelerations of the
        period's end carried over, as one long run would go on. (Recomputing the accelerations
        from the state at each restart would make a jump of the inputs exact, but link 2's tip
        and the rotor are nearly massless rotations, whose accelerations at a restart are huge
        and ring.) So an input held over the period acts about half a step late in the
        period's first step: the plant runs driven actuators with short periods
        (:class:`rigsim.exact_plant.ExactPlant`, ``friction_substeps``)."""
        self._periods += 1
        mbs, s, solver = self.mbs, self.settings, self.solver
        ti = s.timeIntegration
        ti.startTime = (self._periods - 1) * self.period_s
        ti.endTime = self._periods * self.period_s
        ti.numberOfSteps = self.steps
        acc = mbs.systemData.GetODE2Coordinates_tt()
        solver.InitializeSolverInitialConditions(mbs, s)
        mbs.systemData.SetODE2Coordinates_tt(acc)
        ok = solver.SolveSteps(mbs, s)
        if not ok or not np.all(np.isfinite(mbs.systemData.GetODE2Coordinates())):
            raise PhysicsError(f"exact-beam plant: the integrator failed at t = {self.time_s:.4f} s")
        mbs.systemData.SetSystemState(mbs.systemData.GetSystemState(), configuration=self.exu.ConfigurationType.Initial)
        self.time_s = self._periods * self.period_s

    # --- state --------------------------------------------------------------------------------
    def coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """(total ODE2 coordinates, their velocities): reference + displacement."""
        sd = self.mbs.systemData
        return self._ref + np.asarray(sd.GetODE2Coordinates()), np.asarray(sd.GetODE2Coordinates_t())

    def actuators(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions a, b, gamma [m, m, rad], velocities) now."""
        q, v = self.coordinates()
        i2, i3 = self._i2[-1], self._i3[0]
        pos = np.array([q[self._i_a], q[self._i_b] - self.cfg.geometry.slider_b_offset_m, q[i3 + 2] - q[i2 + 2]])
        vel = np.array([v[self._i_a], v[self._i_b], v[i3 + 2] - v[i2 + 2]])
        return pos, vel

    def alpha(self) -> float:
        return float(self.coordinates()[0][self._i_1 + 2])

    def link_nodes(self, link: int) -> np.ndarray:
        """(nodes, 3) x [m], y [m], cross-section angle [rad] of link 2 or 3's nodes now."""
        q, _ = self.coordinates()
        idx = self._i2 if link == 2 else self._i3
        return np.column_stack([q[idx], q[idx + 1], q[idx + 2]])

    def ee_pose(self) -> np.ndarray:
        """(3,) gripper point [m, m] and its cross-section angle [rad]."""
        return self.link_nodes(3)[-1].copy()

    def curvature(self, link: int, x: float) -> float:
        """Curvature [1/m] of the element holding ``x`` (link frame: link 2 from B, link 3 from the motor)."""
        nodes = self.link_nodes(link)
        xs = self.x2 if link == 2 else self.x3
        e = int(np.clip(np.searchsorted(xs, x, side="right") - 1, 0, len(xs) - 2))
        return float((nodes[e + 1, 2] - nodes[e, 2]) / (xs[e + 1] - xs[e]))

    def point_on_link3(self, x: float) -> np.ndarray:
        """(2,) position [m] of link 3's material point at ``x`` from the motor (linear between nodes)."""
        nodes = self.link_nodes(3)
        return np.array([np.interp(x, self.x3, nodes[:, 0]), np.interp(x, self.x3, nodes[:, 1])])

    def deflections(self) -> np.ndarray:
        """(2,) elastic coordinates comparable to the FFRF model's first ones: the motor point's
        deflection from link 2's chord O2-B, and the gripper's deflection from link 3's base
        tangent [m] (each signed along the frame's y-axis)."""
        n2, n3 = self.link_nodes(2), self.link_nodes(3)
        o2, b = n2[0, :2], n2[self.sec21.elements, :2]
        ex = (b - o2) / np.linalg.norm(b - o2)
        q2 = _cross(ex, n2[-1, :2] - b)
        th = n3[0, 2]
        q3 = _cross(np.array([np.cos(th), np.sin(th)]), n3[-1, :2] - n3[0, :2])
        return np.array([q2, q3])


def add_beams(mbs, nodes: list[int], sec: Section, beta_s: float) -> list[int]:
    """Geometrically exact elements of ``sec`` between consecutive ``nodes`` (damping factor beta [s])."""
    from exudyn.itemInterface import ObjectBeamGeometricallyExact2D

    d_b, d_a, d_s = sec.damped(beta_s)
    le = sec.length_m / sec.elements
    return [mbs.AddObject(ObjectBeamGeometricallyExact2D(
        nodeNumbers=[n0, n1], length=le, massPerLength=sec.mu, crossSectionInertia=sec.rho_i,
        bendingStiffness=sec.ei, axialStiffness=sec.ea, shearStiffness=sec.ga,
        bendingDamping=d_b, axialDamping=d_a, shearDamping=d_s))
        for n0, n1 in zip(nodes[:-1], nodes[1:], strict=True)]


def static_cantilever(sec: Section, tip_force_n: tuple[float, float], load_steps: int = 20) -> np.ndarray:
    """Tip (x [m], y [m], angle [rad]) of a straight cantilever along x, clamped at the origin,
    under a dead tip force (F_x, F_y) [N], solved statically with load stepping."""
    exu = import_exudyn()
    from exudyn.itemInterface import Force, MarkerNodeCoordinate, MarkerNodePosition, NodePointGround
    from exudyn.itemInterface import ObjectConnectorCoordinate as Coordinate

    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    xs = np.linspace(0.0, sec.length_m, sec.elements + 1)
    nodes = [mbs.AddNode(NodeRigidBody2D_at(exu, np.array([x, 0.0]), 0.0)) for x in xs]
    add_beams(mbs, nodes, sec, 0.0)
    ground = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=mbs.AddNode(NodePointGround()), coordinate=0))
    for k in range(3):
        mbs.AddObject(Coordinate(markerNumbers=[ground, mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0],
                                                                                           coordinate=k))]))
    mbs.AddLoad(Force(markerNumber=mbs.AddMarker(MarkerNodePosition(nodeNumber=nodes[-1])),
                      loadVector=[tip_force_n[0], tip_force_n[1], 0.0]))
    mbs.Assemble()
    s = exu.SimulationSettings()
    s.staticSolver.numberOfLoadSteps = load_steps
    s.staticSolver.verboseMode = 0
    s.staticSolver.newton.relativeTolerance = 1e-10
    # [N]: above the round-off floor, which grows with EA / element length (see ExactRig)
    s.staticSolver.newton.absoluteTolerance = 1e-15 * sec.ea * sec.elements
    s.solution.file.write = False
    s.show.computationTime = False
    mbs.SolveStatic(s)
    i = mbs.GetNodeODE2Index(nodes[-1])
    q = np.asarray(mbs.systemData.GetODE2Coordinates())[i : i + 3]
    return np.array([sec.length_m + q[0], q[1], q[2]])


def NodeRigidBody2D_at(exu, r: np.ndarray, phi: float):  # noqa: N802 - named for the Exudyn item it builds
    """A rigid-body node at position r [m] with reference angle phi [rad]."""
    from exudyn.itemInterface import NodeRigidBody2D

    return NodeRigidBody2D(referenceCoordinates=[float(r[0]), float(r[1]), float(phi)])
