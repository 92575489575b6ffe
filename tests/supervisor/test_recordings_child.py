"""On the wall-clock rig a recording is written by a child process: the
daemon's process only snapshots the ring and hands it over, the file is the
one the MCAP reader expects, and a writer that fails leaves an error in
status and no file."""

from __future__ import annotations

from pathlib import Path

from slipd.telemetry import mcap_writer
from slipd.telemetry.recordings import read_recording


def test_a_running_daemons_recording_is_written_by_a_child(make_rig, wait_until, monkeypatch):
    rig = make_rig("floor-a", realtime=True)
    assert rig.sup.recordings_in_child
    wait_until(rig.ready, 10.0, what="drives and IMU heard from")

    def not_here(*a, **k):
        raise AssertionError("the daemon's process wrote a recording itself")

    monkeypatch.setattr(mcap_writer, "write_mcap", not_here)
    # Wait for the rows, not a time: a loaded machine runs fewer cycles in it.
    wait_until(lambda: len(rig.sup.recorder) >= 300, 20.0, what="0.3 s of cycles recorded")
    rig.sup.record(seconds=0.3, name="child.mcap")
    wait_until(lambda: rig.sup.status()["recording"]["last_record"], 20.0,
               what="the recording")
    rec = rig.sup.status()["recording"]
    assert rec["error"] == "", rec
    doc = read_recording(rec["last_record"])
    assert doc["reason"] == "on demand" and len(doc["columns"]["t_s"]) >= 250
    assert "config" in doc["meta"]


def test_a_failing_writer_leaves_an_error_and_no_file(make_rig, wait_until):
    rig = make_rig("floor-a", realtime=True)
    wait_until(rig.ready, 10.0, what="drives and IMU heard from")
    rig.sup.cfg.recordings_dir.mkdir(parents=True, exist_ok=True)
    target = Path(rig.sup.cfg.recordings_dir) / "blocked.mcap"
    target.mkdir()  # the final name is taken by a directory: the rename fails
    rig.sup.record(seconds=0.2, name="blocked.mcap")
    wait_until(lambda: rig.sup.status()["recording"]["error"], 20.0, what="the error")
    err = rig.sup.status()["recording"]["error"]
    assert err.startswith(f"cannot write {target}: the recording writer exited with status 1")
    assert "\n" not in err
    assert target.is_dir() and not list(target.parent.glob(".blocked.mcap.*.tmp"))

