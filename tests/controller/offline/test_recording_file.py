"""Recordings read back whole or cut: a footer-less file (its recorder killed) is read by a stream
walk with a warning, its cut last record skipped; a file that is not MCAP or is damaged inside is
a clear error. The writer is the recorder's own (:class:`RecordingWriter`), without a bus."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from controller.offline.recording_file import IncompleteRecordingWarning, open_recording
from controller.offline.replay import scenario_from_recording
from controller.runtime.recording import RecordingWriter
from controller.wire import protocol as P
from rigsim.errors import ConfigError

PREFIX = "flexteleop/unit"
PER_CHUNK = 50  # messages between two flushes: one chunk each
TOKEN = "test-console-token-0123"  # the operator lease's: the replay takes only the holder's commands


def _cmd(k: int) -> P.OperatorCommand:
    return P.OperatorCommand(
        sender="test-console", seq=k, stamp_ns=1_000_000 * k, velocity=(0.01, 0.0, 0.0), source="script", deadman=True,
        token=TOKEN,
    )


def _lease(k: int) -> P.Lease:
    return P.Lease(sender="test-console", seq=k, stamp_ns=1_000_000 * k, action="take", duration_s=0.5, token=TOKEN)


def _setpoint(k: int) -> P.ActuatorSetpoint:
    return P.ActuatorSetpoint(
        sender="test-controller", seq=k, stamp_ns=1_000_000 * k, position=(1e-5 * k, 0.0, 0.0), velocity=(0.01, 0, 0)
    )


def _write(path: Path, chunks: int, finish: bool) -> list[int]:
    """``chunks`` flushed chunks of PER_CHUNK commands and as many setpoints (log time k ms);
    the file size after the header and after each flush [bytes]."""
    sizes = []
    with open(path, "wb") as f:
        w = RecordingWriter(f, PREFIX)
        sizes.append(f.tell())
        k = 0
        for _ in range(chunks):
            for _ in range(PER_CHUNK):
                if k % 25 == 0:  # the lease renewed every 25 ms
                    w.add("console/lease", _lease(k), 1_000_000 * k)
                w.add("console/cmd", _cmd(k), 1_000_000 * k)
                w.add("controller/setpoint", _setpoint(k), 1_000_000 * k + 1)
                k += 1
            w.flush()
            sizes.append(f.tell())
        if finish:
            w.finish()
    return sizes


def _seqs(rec) -> list[tuple[str, int]]:
    return [(name, json.loads(data)["seq"]) for name, _, data in rec.messages()]


def _expected(chunks: int) -> list[tuple[str, int]]:
    return [
        (n, k)
        for k in range(chunks * PER_CHUNK)
        for n in (("console/lease",) if k % 25 == 0 else ()) + ("console/cmd", "controller/setpoint")
    ]


def _cut(path: Path, size: int) -> None:
    with open(path, "r+b") as f:
        f.truncate(size)


def test_a_complete_recording_reads_whole_without_warning(tmp_path):
    path = tmp_path / "whole.mcap"
    _write(path, 3, finish=True)
    rec = open_recording(path)
    assert rec.complete and rec.warning == "" and rec.valid_bytes == rec.size
    assert _seqs(rec) == _expected(3)


def test_a_recording_cut_mid_chunk_gives_every_whole_chunk_and_a_warning(tmp_path):
    """A file cut in the middle of its 4th chunk (as a kill during that write leaves it): the 3
    whole chunks are read, in order, and the warning says so; the replay reads it too."""
    path = tmp_path / "cut.mcap"
    sizes = _write(path, 4, finish=False)
    _cut(path, (sizes[3] + sizes[4]) // 2)
    rec = open_recording(path)
    assert not rec.complete
    assert rec.valid_bytes <= sizes[3] and rec.valid_bytes > sizes[2]  # the 3rd chunk's indexes follow it
    assert "has no footer" in rec.warning and "stream walk" in rec.warning and "cut at byte" in rec.warning
    assert _seqs(rec) == _expected(3)
    with pytest.warns(IncompleteRecordingWarning, match="has no footer"):
        sc = scenario_from_recording(path)
    assert sc.samples.shape[0] >= 3 * PER_CHUNK  # every recovered command (and the watchdog's zero)
    assert sc.samples[3 * PER_CHUNK - 1, 0] == pytest.approx((3 * PER_CHUNK - 1) * 1e-3)


@pytest.mark.parametrize("extra", [0, 1, 5, 9], ids=["at-a-boundary", "opcode-only", "in-the-head", "head-whole"])
def test_a_recording_cut_at_or_just_after_a_record_boundary(tmp_path, extra):
    """Killed right after a flush (at a record boundary) every flushed message is there; a
    few bytes of the next record (its head cut, or the head whole and no body) are skipped."""
    path = tmp_path / "boundary.mcap"
    sizes = _write(path, 3, finish=False)
    with open(path, "r+b") as f:  # the 4th chunk: a fresh write of a few bytes only
        f.seek(sizes[2])
        f.truncate(sizes[2] + extra) if extra else f.truncate(sizes[2])
    rec = open_recording(path)
    assert not rec.complete and rec.valid_bytes == sizes[2]
    assert ("skipped" in rec.warning) == (extra > 0)
    assert _seqs(rec) == _expected(2)


def test_a_finished_file_without_its_final_magic_is_read_with_a_warning(tmp_path):
    path = tmp_path / "nomagic.mcap"
    _write(path, 2, finish=True)
    _cut(path, path.stat().st_size - 8)
    rec = open_recording(path)
    assert not rec.complete and "has no footer" in rec.warning
    assert _seqs(rec) == _expected(2)


def test_a_file_with_zeros_after_its_records_is_read_up_to_them(tmp_path):
    """A file extended with zeros (a file system's unwritten blocks after a crash): the records
    before them are read, the zeros skipped."""
    path = tmp_path / "zeros.mcap"
    sizes = _write(path, 2, finish=False)
    with open(path, "ab") as f:
        f.write(bytes(4096))
    rec = open_recording(path)
    assert rec.valid_bytes == sizes[2] and "no valid record from byte" in rec.warning
    assert _seqs(rec) == _expected(2)


def test_not_a_recording_or_damaged_inside_is_a_clear_error(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(ConfigError, match="is empty"):
        open_recording(empty)
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    with pytest.raises(ConfigError, match="not an MCAP file"):
        open_recording(text)
    with pytest.raises(ConfigError, match="cannot open"):
        open_recording(tmp_path / "absent.mcap")
    damaged = tmp_path / "damaged.mcap"
    sizes = _write(damaged, 3, finish=True)
    data = bytearray(damaged.read_bytes())
    mid = (sizes[1] + sizes[2]) // 2  # inside the 2nd chunk's compressed body
    data[mid : mid + 16] = bytes(b ^ 0xFF for b in data[mid : mid + 16])
    damaged.write_bytes(bytes(data))
    with pytest.raises(ConfigError, match="damaged inside its data"):
        list(open_recording(damaged).messages())
