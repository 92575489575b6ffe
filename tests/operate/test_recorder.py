import numpy as np
import pytest

from slipd.recorder import FlightRecorder, RecordingError, read_recording, write_recording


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
    path = r.dump(tmp_path / "f.msgpack", "fault 31", meta={"fault": 31})
    doc = read_recording(path)
    assert doc["reason"] == "fault 31" and doc["meta"] == {"fault": 31}
    np.testing.assert_array_equal(doc["columns"]["tau_l_nm"], snap["tau_l_nm"])


def test_bad_recordings_are_refused(tmp_path):
    p = tmp_path / "x"
    p.write_bytes(b"nonsense")
    with pytest.raises(RecordingError, match="not a slipd recording"):
        read_recording(p)
    write_recording(p, {"a": np.zeros(3)}, 10, "t")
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
