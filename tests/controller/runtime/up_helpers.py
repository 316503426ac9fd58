"""``flexteleop up`` as a real process for the lifecycle tests: started with its stderr read line
by line (each with its arrival time), its descendants found in /proc."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path


def descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (children, their children, ...), from /proc."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            parent[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        todo += kids
    return [p for p in out if alive(p)]


def alive(pid: int) -> bool:
    """Running (a zombie, dead but not reaped, is not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def kind(pid: int) -> str:
    """What a child of up is: ``controller``, ``rigsim``, ``record`` or ``console``."""
    argv = cmdline(pid).split()
    if "controller.cli" in argv:
        return argv[argv.index("controller.cli") + 1]
    return "console" if "console" in argv else "?"


class Up:
    """``flexteleop up ARGS`` on ``tcp/127.0.0.1:<port>`` with ``prefix``; ``lines``: its stderr
    (and its children's) as (monotonic time, line)."""

    def __init__(self, port: int, prefix: str, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "controller.cli", "up", "--no-pin", "--prefix", prefix,
             "--listen", f"tcp/127.0.0.1:{port}", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        self.first_line = self.proc.stdout.readline() if self.proc.stdout else ""
        self.lines: list[tuple[float, str]] = []
        self.prefix = prefix
        self.seen: set[int] = set()  # its children found so far (killed by close, even orphaned)
        self.eof = threading.Event()  # every writer of the stderr pipe (up and its children) closed it
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append((time.monotonic(), line.rstrip("\n")))
        self.eof.set()

    def stderr(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def wait_line(self, text: str, timeout: float) -> float:
        """The arrival time of the first stderr line containing ``text``."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            for t, line in list(self.lines):
                if text in line:
                    return t
            time.sleep(0.01)
        raise AssertionError(f"no line with {text!r} within {timeout} s; stderr:\n{self.stderr()}")

    def children(self, n: int, timeout: float) -> list[int]:
        """Its ``n`` children, once they are all there."""
        t_end = time.monotonic() + timeout
        while True:
            kids = descendants(self.proc.pid)
            self.seen.update(kids)
            if len(kids) >= n or time.monotonic() > t_end:
                return kids
            time.sleep(0.05)

    def close(self) -> None:
        """Kill it and whatever it left (a failing test leaves nothing running either)."""
        left = set(descendants(self.proc.pid)) | self.seen
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for p in left:
            if alive(p) and self.prefix in cmdline(p):  # still ours (a pid is not reused by another)
                os.kill(p, 9)
        self.eof.wait(5.0)
