"""Classical RK4 stage arithmetic for the integrator kernels (public): in place, no allocation.

Every integrator of flexteleop steps a second-order system (q, q') with classical RK4 and
keeps, per state vector x (n,), its stage slopes k (4, n) and a stage-state vector (n,) in
preallocated rows of its flat buffers. With the nodes c = (0, 1/2, 1/2, 1) and the step h [s]:

    stage s:  x_s = x (s = 0),   x_s = x + (c_s h) k_{s-1} (s = 1, 2, 3)   -> rk4_stage_state
              k_s = the right-hand side at stage s (the caller's)           -> rk4_set_slope
    end:      x  += h / 6 (k_0 + 2 k_1 + 2 k_2 + k_3)                       -> rk4_combine

:func:`rk4_node` gives c_s, for inputs the caller interpolates inside the step. The users:
:func:`rigsim.dynamics.rk4_step` and ``rk4_step_prescribed`` (the simulated rig) and
:func:`controller.control._inverse.inverse_rk4_step` (the flexible inversion). The floating-point
expressions are fixed -- ``(c_s * h) * k``, ``h / 6.0 * (k0 + 2 k1 + 2 k2 + k3)`` -- and stage 0 is
a copy (not x + 0 k): the integrators' results are bit for bit those of their former inline loops.
All are helpers (inlined into the integrator kernels).
"""

from __future__ import annotations

from rigsim.numerics.jit import helper

RK4_STAGES = 4


@helper
def rk4_node(s):
    """c_s: the fraction of the step at which stage s (0..3) evaluates the right-hand side."""
    return 0.0 if s == 0 else (0.5 if s < 3 else 1.0)


@helper
def rk4_stage_state(x, k, s, h, out):
    """out = the state of stage s: x for s = 0, else x + (c_s h) k[s - 1] (x, out (n,), k (4, n))."""
    n = x.shape[0]
    if s == 0:
        for i in range(n):
            out[i] = x[i]
    else:
        ch = rk4_node(s) * h
        for i in range(n):
            out[i] = x[i] + ch * k[s - 1, i]


@helper
def rk4_set_slope(k, s, d):
    """k[s] = d: stage s's slope (the right-hand side evaluated at its stage state)."""
    for i in range(d.shape[0]):
        k[s, i] = d[i]


@helper
def rk4_combine(x, k, h):
    """In place x += h / 6 (k[0] + 2 k[1] + 2 k[2] + k[3]): the step's end."""
    for i in range(x.shape[0]):
        x[i] += h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
