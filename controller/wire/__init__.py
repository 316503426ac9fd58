"""The wire layer: what the console, the controller and a rig adapter share.

:mod:`~controller.wire.protocol` (every Zenoh payload as a typed message, ``docs/protocol.md``),
:mod:`~controller.wire.bus` (sessions, key expressions, the polled inbox of the 1 kHz loops) and
:mod:`~controller.wire.hand_path` (scripted hand paths, pure numpy). Nothing here imports the
control algorithms, numba or the rig model: the console imports this package and nothing else
of the controller (``console -> wire <- controller``).
"""
