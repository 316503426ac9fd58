"""The console imports the protocol layer only: no control code, no rig model, no numba."""

from __future__ import annotations

import subprocess
import sys


def test_console_loads_no_control_code():
    code = (
        "import sys, console.app, console.hand_script, console.scene, console.panels, console.link, console.inputs;"
        "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in ('controller', 'rigsim', 'numba'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    wire = {"controller.wire.protocol", "controller.wire.bus", "controller.wire.certs", "controller.wire.hand_path"}
    assert set(out) == {"controller", "controller.wire", "rigsim", "rigsim.errors"} | wire, out
