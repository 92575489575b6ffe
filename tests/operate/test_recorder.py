import numpy as np
import pytest

from slipd.recorder import FlightRecorder
from slipd.telemetry.recordings import RecordingError, read_recording, write_msgpack_recording


class Tel:
    __slots__ = ("t_s", "tau_l_nm", "saturated")


def test_ring_keeps_the_last_seconds_in_order(tmp_path):
    r = FlightRecorder(("t_s", "tau_l_nm", "saturated"), rate_hz=100, seconds=1.0)
    t = Tel()
    for k in range(250):
        t.t_s, t.tau_l_nm, t.saturated = k / 100, float(k), k % 2 == 0
        r.record(t)
    snap = r.snapshot()
    assert len(r) == 100
    np.testing.assert_allclose(snap["t_s"], np.arange(150, 250) / 100)
    np.testing.assert_array_equal(snap["saturated"], (np.arange(150, 250) % 2 == 0) * 1.0)
    last = r.snapshot(0.2)
    np.testing.assert_allclose(last["tau_l_nm"], np.arange(230, 250))
    path = tmp_path / "f.msgpack"
    write_msgpack_recording(path, r.snapshot(), r.rate_hz, "fault 31", meta={"fault": 31})
    doc = read_recording(path)
    assert doc["reason"] == "fault 31" and doc["meta"] == {"fault": 31}
    np.testing.assert_array_equal(doc["columns"]["tau_l_nm"], snap["tau_l_nm"])


def test_bad_recordings_are_refused(tmp_path):
    p = tmp_path / "x"
    p.write_bytes(b"nonsense")
    with pytest.raises(RecordingError, match="not a slipd recording"):
        read_recording(p)
    write_msgpack_recording(p, {"a": np.zeros(3)}, 10, "t")
    import msgpack
    doc = msgpack.unpackb(p.read_bytes())
    doc["version"] = 7
    p.write_bytes(msgpack.packb(doc))
    with pytest.raises(RecordingError, match="version 7"):
        read_recording(p)
    with pytest.raises(RecordingError, match="cannot read"):
        read_recording(tmp_path / "missing")


def test_one_field_recorder():
    r = FlightRecorder(("t_s",), rate_hz=10, seconds=1.0)
    t = Tel()
    for k in range(12):
        t.t_s = float(k)
        r.record(t)
    np.testing.assert_array_equal(r.snapshot()["t_s"], np.arange(2, 12))


def test_retention_removes_the_oldest_first_and_never_the_protected(tmp_path):
    import os

    from slipd.retention import prune, usage

    for i in range(5):
        p = tmp_path / f"fault-{i}.mcap"
        p.write_bytes(b"x" * 1000)
        os.utime(p, (1000 + i, 1000 + i))
    (tmp_path / ".fault-5.mcap.abc.tmp").write_bytes(b"x" * 5000)  # being written
    (tmp_path / "notes.txt").write_bytes(b"x" * 5000)              # not ours
    removed, left = prune(tmp_path, keep_files=3, keep_bytes=0)
    assert [p.name for p in removed] == ["fault-0.mcap", "fault-1.mcap"]
    assert (left.files, left.bytes) == (3, 3000) and usage(tmp_path) == left
    # by size, and the newest one is protected even when it is the oldest by mtime
    os.utime(tmp_path / "fault-2.mcap", (10, 10))
    removed, left = prune(tmp_path, keep_files=0, keep_bytes=2000,
                          protect=tmp_path / "fault-2.mcap")
    assert [p.name for p in removed] == ["fault-3.mcap"]
    assert (left.files, left.bytes) == (2, 2000)  # fault-2 (protected) and fault-4 remain
    removed, left = prune(tmp_path, keep_files=1, keep_bytes=0,
                          protect=tmp_path / "fault-2.mcap")
    assert [p.name for p in removed] == ["fault-4.mcap"] and left.files == 1
    assert (tmp_path / ".fault-5.mcap.abc.tmp").exists() and (tmp_path / "notes.txt").exists()
