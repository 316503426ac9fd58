"""``flexteleop simulate`` end to end, as a user runs it: a subprocess, small input files, the
output CSV read back; bad input gives one error line naming file, row and column, no traceback."""

from __future__ import annotations

import csv
import importlib.util
import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest

from controller.cli import SIMULATE_PLANTS
from controller.offline.simulate import PLANTS
from controller.wire import protocol as P

MIDDLE_GRIPPER = (1.275, 0.570)  # docs/rig.md [m]


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "controller.cli", "simulate", *args], capture_output=True, text=True,
                          timeout=timeout)


def write_csv(path: Path, header: list[str], rows: list[list[object]]) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def ramp_rows(seconds: float, n: int = 11) -> list[list[object]]:
    """a from 0 to 2 mm and gamma to 10 mrad, linearly (speeds 20 mm/s, 0.1 rad/s)."""
    return [[t, 0.002 * t / seconds, 0.0, 0.01 * t / seconds] for t in np.linspace(0.0, seconds, n)]


def read_out(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_the_plant_choices_are_the_tools() -> None:
    assert tuple(PLANTS) == SIMULATE_PLANTS


def test_csv_through_the_default_plant(tmp_path: Path) -> None:
    src = write_csv(tmp_path / "act.csv", ["t_s", "a_m", "b_m", "gamma_rad"], ramp_rows(0.1))
    out = tmp_path / "ee.csv"
    res = run_cli("--actuators", str(src), "--ideal-servos", "--out", str(out))
    assert res.returncode == 0, res.stderr
    header, rows = read_out(out)
    assert header[:4] == ["t_s", "ee_x_m", "ee_y_m", "ee_theta_rad"]
    assert {"a_m", "gamma_rad", "qe3_1_m"} <= set(header)
    assert len(rows) == 100  # 0.1 s at the 1 kHz servo rate
    data = np.array(rows, dtype=float)
    assert data[0, 0] == pytest.approx(0.001) and data[-1, 0] == pytest.approx(0.1)
    assert data[0, 1:3] == pytest.approx(MIDDLE_GRIPPER, abs=2e-3)
    assert data[-1, header.index("a_m")] == pytest.approx(0.002, abs=1e-9)  # ideal servos: on the trajectory
    assert data[-1, header.index("gamma_rad")] == pytest.approx(0.01, abs=1e-9)


def test_the_linear_plant_is_the_default_without_its_second_order_terms(tmp_path: Path) -> None:
    """gamma 0 -> 0.3 rad in 0.3 s bends link 3 by centimetres: the default (second-order) plant's
    gripper draws in by ~1.25 1/m w^2 against the linear plant's -- 0.1-1 mm; after the first
    period (1 ms, w of micrometres) the two agree to a thousandth of that (at q_e = 0 the two
    models coincide)."""
    rows = [[t, 0.0, 0.0, 0.3 * t / 0.3] for t in np.linspace(0.0, 0.3, 31)]
    src = write_csv(tmp_path / "act.csv", ["t_s", "a_m", "b_m", "gamma_rad"], rows)
    ee = {}
    for plant in ("default", "linear"):
        out = tmp_path / f"{plant}.csv"
        res = run_cli("--actuators", str(src), "--plant", plant, "--ideal-servos", "--out", str(out))
        assert res.returncode == 0, res.stderr
        ee[plant] = np.array(read_out(out)[1], dtype=float)[:, 1:3]
    diff = np.linalg.norm(ee["default"] - ee["linear"], axis=1)
    assert diff[0] < 1e-3 * diff.max() and 1e-4 < diff.max() < 5e-3, (diff[0], diff.max())


@pytest.mark.skipif(importlib.util.find_spec("exudyn") is None, reason="needs the 'exact' extra")
def test_csv_with_velocities_through_the_exact_plant(tmp_path: Path) -> None:
    rows = [[*r, 0.04, 0.0, 0.2] for r in ramp_rows(0.05, 6)]  # the ramp's speeds over 50 ms
    rows[0][4:] = [0.0, 0.0, 0.0]
    src = write_csv(tmp_path / "act.csv", ["t_s", "a_m", "b_m", "gamma_rad", "a_dot_m_per_s", "b_dot_m_per_s",
                                           "gamma_dot_rad_per_s"], rows)
    out = tmp_path / "ee.csv"
    res = run_cli("--actuators", str(src), "--plant", "exact", "--ideal-servos", "--out", str(out))
    assert res.returncode == 0, res.stderr
    header, lines = read_out(out)
    assert header == ["t_s", "ee_x_m", "ee_y_m", "ee_theta_rad", "a_m", "b_m", "gamma_rad", "alpha_rad", "qe2_m",
                      "qe3_m"]
    data = np.array(lines, dtype=float)
    assert len(data) == 50
    assert data[-1, 4] == pytest.approx(0.002, abs=1e-7) and data[-1, 6] == pytest.approx(0.01, abs=1e-7)
    assert data[-1, 1:3] == pytest.approx(MIDDLE_GRIPPER, abs=5e-3)


BAD = {
    "missing column": (["t_s", "a_m", "b_m"], [[0, 0, 0], [1, 0, 0]], ["header", "missing", "gamma_rad"]),
    "unknown column": (["t_s", "a_m", "b_m", "gamma_rad", "c_m"], [[0, 0, 0, 0, 0]], ["header", "unknown", "c_m"]),
    "two of three velocities": (["t_s", "a_m", "b_m", "gamma_rad", "a_dot_m_per_s", "b_dot_m_per_s"],
                                [[0, 0, 0, 0, 0, 0]], ["header", "velocity columns"]),
    "time backwards": (["t_s", "a_m", "b_m", "gamma_rad"], [[0, 0, 0, 0], [0.2, 0, 0, 0], [0.1, 0, 0, 0]],
                       ["row 4, column t_s", "does not increase"]),
    "not a number": (["t_s", "a_m", "b_m", "gamma_rad"], [[0, 0, 0, 0], [0.1, "x", 0, 0]], ["row 3, column a_m"]),
    "not finite": (["t_s", "a_m", "b_m", "gamma_rad"], [[0, 0, 0, 0], [0.1, 0, "nan", 0]],
                   ["row 3, column b_m", "finite"]),
    "out of range": (["t_s", "a_m", "b_m", "gamma_rad"], [[0, 0, 0, 0], [1.0, 0, 0.15, 0]],
                     ["sample 2", "column b_m", "range"]),
    "too fast": (["t_s", "a_m", "b_m", "gamma_rad"], [[0, 0, 0, 0], [0.01, 0.1, 0, 0]],
                 ["sample 1", "column a_m", "speed"]),
    "one sample": (["t_s", "a_m", "b_m", "gamma_rad"], [[0, 0, 0, 0]], ["at least 2 samples"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_csv_is_one_clear_error(tmp_path: Path, case: str) -> None:
    header, rows, words = BAD[case]
    src = write_csv(tmp_path / "bad.csv", header, rows)
    res = run_cli("--actuators", str(src), "--out", str(tmp_path / "out.csv"))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert res.stderr.startswith("flexteleop simulate: error: ")
    for w in words:
        assert w in res.stderr, (w, res.stderr)
    assert "bad.csv" in res.stderr


def test_missing_file_is_an_error_too(tmp_path: Path) -> None:
    res = run_cli("--actuators", str(tmp_path / "none.csv"), "--out", str(tmp_path / "out.csv"))
    assert res.returncode == 2 and "Traceback" not in res.stderr and "none.csv" in res.stderr


def write_recording(path: Path, seconds: float) -> None:
    """A rig on the bus: measurements at 1 kHz (encoders: gamma ramping), a camera frame each 10 ms."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="flexteleop-test")
        schema = writer.register_schema("RigMeasurement", "jsonschema", b"{}")
        channel = writer.register_channel(P.key(P.DEFAULT_PREFIX, "rig/measurement"), "json", schema)
        for k in range(int(seconds * 1000) + 1):
            t = 5.0 + k * 1e-3  # the rig clock need not start at 0
            gamma = 0.02 * k * 1e-3 / seconds
            frame = P.CameraSample(t_capture_s=t - 0.003, ee_pose=(1.275, 0.57, 0.71), markers=[])
            cam = frame if k % 10 == 5 else None
            msg = P.RigMeasurement(sender="rig", seq=k, stamp_ns=k, t_s=t, encoders=(0.0, 0.0, gamma, -1.19),
                                   strains=(0.0, 0.0), currents=(0.0, 0.0, 0.0), camera=cam)
            writer.add_message(channel, k, msgspec.json.encode(msg), k, k)
        writer.finish()


def test_recording_input_writes_the_camera_alongside(tmp_path: Path) -> None:
    src = tmp_path / "run.mcap"
    write_recording(src, 0.1)
    out = tmp_path / "ee.csv"
    res = run_cli("--actuators", str(src), "--ideal-servos", "--out", str(out))
    assert res.returncode == 0, res.stderr
    header, rows = read_out(out)
    assert header[-4:] == ["cam_t_s", "cam_x_m", "cam_y_m", "cam_theta_rad"]
    assert len(rows) == 100
    with_cam = [r for r in rows if r[-4]]
    assert len(with_cam) == 10  # frames captured from 2 ms on, every 10 ms; the one before t = 0 left out
    t_row, t_cam = float(with_cam[0][0]), float(with_cam[0][-4])
    assert t_cam == pytest.approx(0.002) and t_row == pytest.approx(0.002)  # on the row whose period holds it
    assert float(rows[-1][header.index("gamma_rad")]) == pytest.approx(0.02, abs=1e-6)
