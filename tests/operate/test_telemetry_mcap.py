"""MCAP recordings (issue 15): a lockstep fault dump opens with the `mcap`
reader and holds every channel with its schema and an exact message count,
two runs give the same messages, the columns come back exactly, and bad
files are refused in one line by `slipd plot`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from hil.lockstep import lockstep_rig
from slipd.recorder import FlightRecorder
from slipd.safety import State
from slipd.supervisor import RECORDED_FIELDS
from slipd.telemetry import channels as ch
from slipd.telemetry.mcap_writer import McapRecording, write_mcap
from slipd.telemetry.recordings import RecordingError, read_recording, write_msgpack_recording

SLIPD = str(Path(sys.executable).parent / "slipd")

PLAIN = {t.name: t.schema_name for t in ch.TOPICS}
FOXGLOVE = {"/slipd/pose": "foxglove.PoseInFrame",
            "/slipd/reference/pose": "foxglove.PoseInFrame",
            "/tf": "foxglove.FrameTransform", "/slipd/events": "foxglove.Log"}
# The fault below: drive error injected 1.5 s after the drives were heard
# from, on floor-a, seed 1 -- in lockstep, the same cycle on every machine.
DUMP_ROWS = 1650
DUMP_EVENTS = 4  # state idle, idle -> arming, arming -> running, running -> fault; + the fault


def _fault_dump(tmp_path: Path, name: str) -> Path:
    with lockstep_rig("floor-a", state_dir=str(tmp_path / name)) as ls:
        ls.wait_ready()
        ls.sup.start({"type": "line", "length_m": 3.0})
        ls.run_for(1.5)
        ls.robot.force_drive_error(1, "DRV_FAULT")
        ls.run_until(lambda: ls.sup.status()["recording"]["fault_dumps"] == 1, 1.0,
                     "the fault dump")
        assert ls.sup.state is State.FAULT
        return Path(ls.sup.status()["recording"]["last_fault_dump"])


def _messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.sequence, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def test_fault_dump_is_an_mcap_file_with_every_channel_and_exact_counts(tmp_path):
    first = _fault_dump(tmp_path, "a")
    assert first.suffix == ".mcap" and first.stat().st_mode & 0o777 == 0o640
    with open(first, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: (summary.schemas[c.schema_id].name, c.message_encoding,
                            summary.statistics.channel_message_counts.get(cid, 0))
                  for cid, c in summary.channels.items()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        chunks = {ci.compression for ci in summary.chunk_indexes}
    assert set(topics) == set(PLAIN) | set(FOXGLOVE)
    for topic, (schema, encoding, count) in topics.items():
        assert schema == (PLAIN.get(topic) or FOXGLOVE[topic]) and encoding == "json"
        if topic != "/slipd/events":
            assert count == DUMP_ROWS, (topic, count)
    assert topics["/slipd/events"][2] == DUMP_EVENTS + 1
    assert chunks == {"zstd"}
    md = meta["slipd"]
    assert md["rows"] == str(DUMP_ROWS) and md["software"].startswith("slipd ")
    assert json.loads(md["config"])["telemetry"]["compression"] == "zstd"
    assert json.loads(md["fault"])["name"] == "DRIVE_ERROR"

    # Every message's schema holds: each plain topic carries t_s and its
    # fields; poses are PoseInFrame in the world frame.
    msgs = _messages(first)
    by_topic: dict[str, list[dict]] = {}
    for topic, _, _, data in msgs:
        by_topic.setdefault(topic, []).append(json.loads(data))
    for t in ch.TOPICS:
        assert set(by_topic[t.name][0]) >= {"t_s", *t.fields}, t.name
    pose = by_topic["/slipd/pose"][-1]
    assert pose["frame_id"] == "world" and set(pose["pose"]) == {"position", "orientation"}
    events = [e["message"] for e in by_topic["/slipd/events"]]
    assert events[0] == "state idle" and "running -> fault" in events[-2]
    assert events[-1].startswith("fault 22 DRIVE_ERROR")

    # The columns come back from the file exactly as the recorder held them.
    doc = read_recording(first)
    assert doc["format"] == "mcap" and set(doc["columns"]) == set(RECORDED_FIELDS)
    t = doc["columns"]["t_s"]
    assert len(t) == DUMP_ROWS and np.all(np.diff(t) > 0)
    # Log times are the simulated clock: the file's last message is the
    # last row's loop time.
    assert max(m[1] for m in msgs) == int(round(t[-1] * 1e9))

    # A second lockstep run of the same scenario: the same messages, times
    # and bytes (only the rig's temporary paths in the metadata differ).
    again = _fault_dump(tmp_path, "b")
    assert _messages(again) == msgs


def test_columns_round_trip_and_unusual_values(tmp_path):
    rec = FlightRecorder(RECORDED_FIELDS, 1000.0, 1.0)

    class Row:
        pass

    row = Row()
    for i in range(1500):  # wraps the ring
        for k, f in enumerate(RECORDED_FIELDS):
            setattr(row, f, i * 1e-3 + k * 0.1)
        row.x_m = np.nan if i == 1400 else -1e-300
        row.state_code = 2.0 if i < 1200 else 4.0
        rec.record(row)
    cols = rec.snapshot()
    path = tmp_path / "r.mcap"
    counts = write_mcap(path, cols, rec.rate_hz, "test", {"note": "x"}, compression="lz4",
                        faults=[{"code": 22, "name": "DRIVE_ERROR", "reason": "r", "t_s": 1.3}])
    assert counts["/slipd/state"] == 1000 and counts["/slipd/events"] == 3
    doc = read_recording(path)
    for f in RECORDED_FIELDS:
        assert np.array_equal(doc["columns"][f], cols[f], equal_nan=True), f
    assert doc["meta"]["note"] == "x" and doc["reason"] == "test"
    # rows_since, the live readers' cursor, agrees with the snapshot.
    first, rows = rec.rows_since(0)
    assert first == 500 and np.array_equal(rows[:, 0], cols["t_s"])


def test_one_file_holds_several_runs(tmp_path):
    cols = {"t_s": np.arange(5) * 1e-3, "x_m": np.ones(5), "state_code": np.zeros(5)}
    with McapRecording(tmp_path / "two.mcap", "none") as rec:
        rec.add_run(cols, 1000.0, prefix="/a/nn", meta={"label": "nn"})
        rec.add_run(cols, 1000.0, prefix="/a/pd", meta={"label": "pd"})
        with pytest.raises(ValueError, match="already"):
            rec.add_run(cols, 1000.0, prefix="/a/pd")
    doc = read_recording(tmp_path / "two.mcap")
    assert set(doc["runs"]) == {"/a/nn", "/a/pd"}
    assert doc["runs"]["/a/pd"]["meta"]["label"] == "pd"


def _plot(path: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([SLIPD, "plot", str(path), "-o", str(tmp_path / "p.png")],
                          capture_output=True, text=True, timeout=120)


def test_bad_recordings_are_refused_in_one_line(tmp_path):
    good = tmp_path / "good.mcap"
    write_mcap(good, {"t_s": np.arange(3) * 1e-3, "x_m": np.zeros(3)}, 1000.0, "t")
    raw = good.read_bytes()
    mid = len(raw) // 3
    cases = {
        "missing.mcap": None,
        "garbage.mcap": b"hello, not a recording",
        "truncated.mcap": raw[: len(raw) // 2],
        # a bit flipped inside the chunk: its CRC no longer matches
        "flipped.mcap": raw[:mid] + bytes([raw[mid] ^ 0x01]) + raw[mid + 1:],
        "dir.mcap": "dir",
    }
    from mcap.writer import Writer
    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:  # a valid MCAP file that is not slipd's
        w = Writer(f)
        w.start()
        w.finish()
    cases["other.mcap"] = other.read_bytes()
    for name, content in cases.items():
        p = tmp_path / name
        if content == "dir":
            p.mkdir()
        elif content is not None:
            p.write_bytes(content)
        with pytest.raises(RecordingError):
            read_recording(p)
        r = _plot(p, tmp_path)
        err = r.stderr.strip()
        assert r.returncode == 2 and "\n" not in err and err.startswith("slipd plot: "), \
            (name, r.stderr)
        assert not (tmp_path / "p.png").exists()


def test_plot_reads_the_old_msgpack_format_with_a_deprecation_note(tmp_path):
    n = 50
    cols = {f: np.zeros(n) for f in RECORDED_FIELDS}
    cols["t_s"] = np.arange(n) * 1e-3
    old = tmp_path / "old.msgpack"
    write_msgpack_recording(old, cols, 1000.0, "on demand")
    doc = read_recording(old)
    assert doc["format"] == "msgpack" and len(doc["columns"]["t_s"]) == n
    r = _plot(old, tmp_path)
    assert r.returncode in (0, 3), r.stderr  # 3: matplotlib not installed
    assert "msgpack recordings are deprecated" in r.stderr and "0.2 will not" in r.stderr
