"""rigsim: the flexible multibody model of the rig and the simulated rig (the plant).

Public surface: :mod:`rigsim.config` (rig description), :mod:`rigsim.model` (equations of
motion and kinematics), :mod:`rigsim.simulator` (:class:`~rigsim.simulator.RigSim`, the
simulated rig) and :mod:`rigsim.plant` (the :class:`~rigsim.plant.Plant` seam).
"""

import rigsim._jit  # noqa: F401  (first: points numba's cache at a source-hashed directory)
