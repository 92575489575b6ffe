"""Recordings written by a child process (slipd.telemetry.dump_writer): the
same bytes as the writer in this process, a child that fails or dies leaves
no file under the final name and says why in one line, and the recording
worker holds one job and a bounded number waiting."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest

from slipd.recorder import FlightRecorder
from slipd.supervisor import RECORDED_FIELDS
from slipd.telemetry.dump_writer import WriterError, write_in_child
from slipd.telemetry.mcap_writer import write_mcap
from slipd.telemetry.recordings import read_recording
from slipd.telemetry.worker import RecordingWorker, WorkerBusy


class _Row:
    pass


def _columns(rows: int = 2500) -> dict[str, np.ndarray]:
    """A ring buffer's snapshot, wrapped around once, with unusual values."""
    rec = FlightRecorder(RECORDED_FIELDS, 1000.0, rows / 1000.0 * 0.8)
    row = _Row()
    rng = np.random.default_rng(7)
    for i in range(rows):
        for j, f in enumerate(RECORDED_FIELDS):
            setattr(row, f, float(rng.normal()) * (j + 1))
        row.t_s = 100.0 + i * 1e-3
        row.state_code = float(2 if i < rows // 2 else 6)
        if i == rows - 10:
            row.tau_l_nm = math.nan
            row.tau_r_nm = -math.inf
        rec.record(row)
    return rec.snapshot()


FAULTS = [{"code": 30, "name": "IMU_STALE", "reason": "no IMU sample for 0.1 s",
           "t_s": 101.5}]
META = {"fault": FAULTS[0], "config_source": Path("/etc/slipd/slipd.toml"),
        "config": {"loop": {"rate_hz": 1000.0}, "odd": (1, 2)}, "note": "plain"}


def test_the_child_writes_the_same_bytes_as_the_writer_in_process(tmp_path):
    cols = _columns()
    a, b = tmp_path / "in-process.mcap", tmp_path / "child.mcap"
    kw = {"compression": "zstd", "faults": FAULTS, "time_offset_s": 1.7e9}
    counts_a = write_mcap(a, cols, 1000.0, "fault 30: IMU_STALE", META, **kw)
    counts_b = write_in_child(b, cols, 1000.0, "fault 30: IMU_STALE", META, **kw)
    assert counts_a == counts_b and counts_b["/slipd/events"] == 3
    assert a.read_bytes() == b.read_bytes()
    # columns that are not one table's (handed over column by column): the same file
    c = tmp_path / "columns.mcap"
    write_in_child(c, {k: v.copy() for k, v in cols.items()}, 1000.0, "fault 30: IMU_STALE",
                   META, **kw)
    assert c.read_bytes() == a.read_bytes()
    assert b.stat().st_mode & 0o777 == 0o640
    doc = read_recording(b)
    assert doc["reason"] == "fault 30: IMU_STALE" and doc["meta"]["fault"]["t_s"] == 101.5
    np.testing.assert_array_equal(doc["columns"]["x_m"], cols["x_m"])
    np.testing.assert_array_equal(doc["columns"]["t_s"], cols["t_s"])


def test_a_writer_that_fails_leaves_no_file_and_says_why(tmp_path):
    cols = _columns(200)
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    with pytest.raises(WriterError) as e:
        write_in_child(blocker / "x.mcap", cols, 1000.0, "r")
    msg = str(e.value)
    assert "\n" not in msg and "exited with status 1" in msg and "not-a-dir" in msg, msg
    assert not (blocker / "x.mcap").exists()


def test_a_writer_that_dies_or_hangs_leaves_no_file(tmp_path):
    cols = _columns(200)
    dies = tmp_path / "dies"
    dies.write_text("#!/bin/sh\nkill -9 $$\n")
    dies.chmod(0o755)
    out = tmp_path / "rec" / "fault-30.mcap"
    out.parent.mkdir()
    with pytest.raises(WriterError, match="killed by signal 9"):
        write_in_child(out, cols, 1000.0, "r", python=str(dies))
    hangs = tmp_path / "hangs"
    hangs.write_text("#!/bin/sh\n: > \"$(dirname $0)/rec/.fault-30.mcap.abc.tmp\"\nexec sleep 30\n")
    hangs.chmod(0o755)
    with pytest.raises(WriterError, match="took more than 0.5 s; killed"):
        write_in_child(out, cols, 1000.0, "r", python=str(hangs), timeout_s=0.5)
    assert list(out.parent.iterdir()) == []  # no file, no temporary


def test_the_worker_runs_one_job_and_refuses_beyond_its_queue():
    w = RecordingWorker(max_waiting=2)
    release = threading.Event()
    started = threading.Event()
    done: list[int] = []

    def job(i: int):
        def run() -> None:
            started.set()
            release.wait(10)
            done.append(i)
        return run

    w.submit(job(0))
    assert started.wait(5)
    w.submit(job(1))
    w.submit(job(2))
    with pytest.raises(WorkerBusy, match=r"^3 recordings are being written or waiting "
                       r"\(at most 1 \+ 2\)$"):
        w.submit(job(3))
    release.set()
    w.flush()
    assert done == [0, 1, 2]
    w.submit(job(4))  # room again
    w.close()
    assert done == [0, 1, 2, 4]
