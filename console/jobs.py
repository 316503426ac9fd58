"""Long-running console actions as child processes: record, replay, paper scenarios.

The console never runs control code itself: a scenario or a replay is the ``flexteleop``
command line in a child process (the same lockstep runner a user runs from a shell), whose
progress bar (stderr, "... 42.0 %") and final JSON (stdout) the console shows. A recording is
``flexteleop record FILE`` on the same bus, stopped with SIGINT.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, field

_PERCENT = re.compile(r"(\d+(?:\.\d+)?)\s*%")


@dataclass
class Job:
    """One child process; ``progress`` 0..1, ``result`` the JSON it printed, ``error`` why it
    failed (its last stderr line)."""

    label: str
    argv: list[str]
    progress: float = 0.0
    result: dict | None = None
    error: str = ""
    done: bool = False
    proc: subprocess.Popen | None = field(default=None, repr=False)

    def start(self) -> Job:
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self._stderr_last = ""
        self._stderr_reader = threading.Thread(target=self._read_stderr, daemon=True)
        self._stderr_reader.start()
        threading.Thread(target=self._read_stdout, daemon=True).start()
        return self

    def _read_stderr(self) -> None:
        last = ""
        buf = ""
        assert self.proc is not None and self.proc.stderr is not None
        while True:
            ch = self.proc.stderr.read(1)
            if not ch:
                break
            if ch in "\r\n":
                m = _PERCENT.findall(buf)
                if m:
                    self.progress = min(1.0, float(m[-1]) / 100.0)
                elif buf.strip():
                    last = buf.strip()
                buf = ""
            else:
                buf += ch
        self._stderr_last = last or buf.strip()

    def _read_stdout(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        out = self.proc.stdout.read()
        rc = self.proc.wait()
        self._stderr_reader.join(timeout=5.0)  # its last line is the reason of a failure
        try:
            self.result = json.loads(out) if out.strip() else None
        except json.JSONDecodeError:
            self.result = None
        if rc != 0:
            self.error = self._stderr_last or f"exit code {rc}"
        else:
            self.progress = 1.0
        self.done = True

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def flexteleop(*args: str) -> list[str]:
    return [sys.executable, "-m", "controller.cli", *args]


def scenario_job(name: str, inversion: str) -> Job:
    return Job(f"scenario {name}", flexteleop("scenario", name, "--inversion", inversion, "--json", "--progress"))


def replay_job(path: str, inversion: str) -> Job:
    return Job(f"replay {path}", flexteleop("replay", path, "--inversion", inversion, "--json", "--progress"))


def record_job(path: str, bus_args: list[str]) -> Job:
    return Job(f"record {path}", flexteleop("record", path, *bus_args))
