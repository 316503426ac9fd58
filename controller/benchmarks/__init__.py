"""Benchmarks (``flexteleop bench``): :mod:`~controller.benchmarks.suite` runs and prints them;
:mod:`~controller.benchmarks.kernels` (inversion, avoidance, lockstep),
:mod:`~controller.benchmarks.rig` (the simulated rig), :mod:`~controller.benchmarks.runtime`
(the 1 kHz processes against the machine's floor) and
:mod:`~controller.benchmarks.inverse_numpy` (the plain-numpy reference of the inversion step
that the kernel is timed and tested against). Results and notes: ``bench/``.
"""
