"""The running system: processes on the Zenoh bus.

:mod:`~controller.runtime.node` (the 1 kHz controller process), its pure parts
(:mod:`~controller.runtime.supervisor`: limit rule, watchdog, rig link, e-stop latch, reset at
rest; :mod:`~controller.runtime.authority`: operator lease and e-stop/reset deduplication;
:mod:`~controller.runtime.params`: live parameters), :mod:`~controller.runtime.rig_node`
(the simulated rig as a process), :mod:`~controller.runtime.clock` (the periodic clock and
step statistics), :mod:`~controller.runtime.placement` and
:mod:`~controller.runtime.processes` (CPUs and child processes), :mod:`~controller.runtime.up`
(``flexteleop up``), :mod:`~controller.runtime.tools` (``status``, ``drive``, ``estop``,
``reset``) and :mod:`~controller.runtime.recording` (MCAP record/replay).
"""
