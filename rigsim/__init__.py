"""rigsim: the flexible multibody model of the rig and the simulated rig (the plant).

Public surface: :mod:`rigsim.errors` and :mod:`rigsim.config` (numba-free: the error hierarchy
and the rig description), :mod:`rigsim.model` (equations of motion and kinematics),
:mod:`rigsim.simulator` (:class:`~rigsim.simulator.RigSim`, the simulated rig),
:mod:`rigsim.plant` (the :class:`~rigsim.plant.Plant` seam), :mod:`rigsim.kernels`,
:mod:`rigsim.dynamics` and :mod:`rigsim.rig_period` (the compiled model, its constrained dynamics
with RK4, and the rig's servo period, for kernels of other packages) and :mod:`rigsim.numerics`
(the numba toolkit). Importing this package imports no numba.
"""
