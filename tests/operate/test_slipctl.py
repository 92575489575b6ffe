"""Every slipctl command end to end: slipctl as a user runs it (a separate
process) against the daemon's control socket on the virtual robot."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from polling import wait_until

from slipd.safety import State
from slipd.telemetry.recordings import read_recording

SLIPCTL = str(Path(sys.executable).parent / "slipctl")
SLIPD = str(Path(sys.executable).parent / "slipd")


def ctl(daemon, *args, env=None, timeout=30):
    return subprocess.run([SLIPCTL, "--socket", str(daemon.socket), *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_status_table_and_json(daemon):
    p = ctl(daemon, "status")
    assert p.returncode == 0, p.stderr
    assert "IDLE" in p.stdout and "drive left" in p.stdout and "imu" in p.stdout
    p = ctl(daemon, "status", "--json")
    s = json.loads(p.stdout)
    assert s["state"] == "idle" and len(s["drives"]) == 2 and s["imu"]["connected"]


def test_gains_get_set_and_invalid(daemon):
    p = ctl(daemon, "gains", "set", "kv=60", "lambda=4")
    assert p.returncode == 0, p.stderr
    assert "kv" in p.stdout and "-> 60.000000 / 60.000000" in p.stdout
    assert daemon.sup.get_gains()["kv"] == [60.0, 60.0]
    p = ctl(daemon, "gains", "set", "kv=-1")
    assert p.returncode == 1
    assert "kv" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert daemon.sup.get_gains()["kv"] == [60.0, 60.0]  # unchanged
    p = ctl(daemon, "gains", "set", "nonsense")
    assert p.returncode == 2 and "name=value" in p.stderr
    p = ctl(daemon, "gains", "get", "--json")
    assert json.loads(p.stdout)["lambda"] == [4.0, 4.0]


def test_start_line_watch_and_finish(daemon):
    p = ctl(daemon, "start", "line", "--length", "1.0", "--speed", "0.5", "--accel", "0.5")
    assert p.returncode == 0, p.stderr
    assert "started line" in p.stdout
    w = ctl(daemon, "watch", "--count", "2", "--interval", "0.1")
    assert w.returncode == 0 and w.stdout.count("tracking error") == 2
    assert "RUNNING" in w.stdout or "ARMING" in w.stdout
    daemon.sup.wait_for_state(State.IDLE, 15.0)
    truth = daemon.robot.truth()
    assert abs(truth["x_m"] - 1.0) < 0.05 and abs(truth["y_m"]) < 0.05


def test_velocity_then_stop(daemon):
    p = ctl(daemon, "velocity", "0.2", "0.0", "--command-timeout", "0")
    assert p.returncode == 0, p.stderr
    wait_until(lambda: daemon.robot.truth()["v_mps"] > 0.1, 5.0, what="moving")
    p = ctl(daemon, "stop")
    assert p.returncode == 0
    daemon.sup.wait_for_state(State.IDLE, 10.0)
    assert abs(daemon.robot.truth()["v_mps"]) < 0.05


def test_estop_refuses_start_until_reset(daemon):
    p = ctl(daemon, "estop")
    assert p.returncode == 0 and "estop" in p.stdout
    assert daemon.sup.state is State.ESTOP
    p = ctl(daemon, "start", "line", "--length", "1")
    assert p.returncode == 1 and "reset" in p.stderr
    p = ctl(daemon, "reset")
    assert p.returncode == 0
    wait_until(lambda: daemon.sup.state is State.IDLE, 5.0, what="idle after reset")


def test_weights_save_and_load(daemon, tmp_path):
    p = ctl(daemon, "weights", "save")
    assert p.returncode == 0, p.stderr
    assert Path(daemon.sup.cfg.weights_path).exists()
    p = ctl(daemon, "weights", "load")
    assert p.returncode == 0, p.stderr
    p = ctl(daemon, "weights", "load", "missing.msgpack")
    assert p.returncode == 1 and "cannot read" in p.stderr
    for bad in (str(tmp_path / "w.msgpack"), "../weights.msgpack", ".hidden", "a/b"):
        p = ctl(daemon, "weights", "save", bad)
        assert p.returncode == 1 and "plain file name" in p.stderr, (bad, p.stderr)
    assert not (tmp_path / "w.msgpack").exists()


def test_record_writes_a_recording(daemon, tmp_path):
    from mcap.reader import make_reader

    out = tmp_path / "rec.mcap"
    p = ctl(daemon, "record", str(out), "--seconds", "1")
    assert p.returncode == 0, p.stderr
    src = Path(daemon.sup.status()["recording"]["last_record"])
    assert src.suffix == ".mcap"
    assert src.stat().st_mode & 0o777 == 0o640  # the control group may read it
    with open(out, "rb") as f:  # the mcap reader opens it with every channel
        summary = make_reader(f).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts.get(cid, 0)
              for cid, c in summary.channels.items()}
    assert {"/slipd/wheels", "/slipd/torque", "/slipd/traction", "/slipd/pose", "/tf",
            "/slipd/events"} <= set(counts)
    doc = read_recording(out)
    assert counts["/slipd/wheels"] == len(doc["columns"]["t_s"])
    n = len(doc["columns"]["t_s"])
    assert 900 <= n <= 1000
    assert np.all(np.diff(doc["columns"]["t_s"]) > 0)  # time-ordered rows
    assert doc["reason"] == "on demand"
    plot = subprocess.run([SLIPD, "plot", str(out), "-o", str(tmp_path / "rec.png")],
                          capture_output=True, text=True, timeout=60)
    assert plot.returncode in (0, 3), plot.stderr  # 3: matplotlib not installed
    if plot.returncode == 0:
        assert (tmp_path / "rec.png").read_bytes()[:4] == b"\x89PNG"


def test_position_fix(daemon):
    """`slipctl fix` says what its fix did: fused (exit 0), or gated with how
    far off and what to do (exit 1, the pose unchanged); `slipctl
    relocalise` takes the next one; `slipctl pose set` moves the pose."""
    est = daemon.sup.estimator
    daemon.robot.on_position_fix = None  # only the operator's fixes from here
    fixes = est.fixes_used
    p = ctl(daemon, "fix", "0.0", "0.0")
    assert p.returncode == 0, p.stderr
    assert "fused" in p.stdout and "pose now" in p.stdout, p.stdout
    assert est.fixes_used > fixes
    p = ctl(daemon, "fix", "7.0", "-3.0")
    assert p.returncode == 1, p.stdout + p.stderr
    assert "gated" in p.stderr and "sigma from the estimate" in p.stderr, p.stderr
    assert abs(est.x_m) < 0.5
    assert ctl(daemon, "relocalise").returncode == 0
    p = ctl(daemon, "fix", "7.0", "-3.0")
    assert p.returncode == 0 and "taken as the pose" in p.stdout, p.stdout + p.stderr
    p = ctl(daemon, "pose", "set", "1.5", "2.5", "0.25")
    assert p.returncode == 0 and "pose set to (1.500, 2.500) m" in p.stdout, p.stdout + p.stderr
    assert abs(est.x_m - 1.5) < 0.01 and abs(est.y_m - 2.5) < 0.01
    p = ctl(daemon, "pose", "set", "nan", "0")
    assert p.returncode == 1 and "must be a finite number" in p.stderr, p.stderr


def test_environment_variable_and_unreachable_socket(daemon, tmp_path):
    env = dict(os.environ, SLIPD_SOCKET=str(daemon.socket))
    p = subprocess.run([SLIPCTL, "status", "--json"], capture_output=True, text=True, env=env,
                       timeout=30)
    assert p.returncode == 0 and json.loads(p.stdout)["state"] == "idle"
    p = subprocess.run([SLIPCTL, "--socket", str(tmp_path / "nope.sock"), "status"],
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 3 and "no slipd socket" in p.stderr


def test_flight_recorder_dumps_on_an_injected_fault(daemon):
    daemon.sup.set_velocity(0.2, 0.0, 0.0)
    # Wall clock: every wait is on its condition, with room for a loaded
    # machine (the dump is written by a child process).
    wait_until(lambda: daemon.sup.state is State.RUNNING, 30.0, what="running")
    wait_until(lambda: daemon.sup.loop.telemetry.nu_l_mps > 0.15, 30.0, what="moving")
    daemon.robot.silence_drive(1, True)
    wait_until(lambda: daemon.sup.state is State.FAULT, 30.0, what="fault")
    status = wait_until(lambda: (s := daemon.sup.status())["recording"]["last_fault_dump"]
                        and s, 60.0, what="fault dump")
    path = status["recording"]["last_fault_dump"]
    doc = read_recording(path)
    cols = doc["columns"]
    assert doc["meta"]["fault"]["code"] == status["fault"]["code"]
    # every cycle since the loop started: from standing, through the run, to the fault
    assert cols["t_s"].shape[0] > 100 and abs(cols["nu_l_mps"][0]) < 0.05
    assert np.all(np.diff(cols["t_s"]) > 0)
    assert np.max(np.abs(cols["nu_l_mps"])) > 0.1  # it was moving before the fault
    assert cols["state_code"][-1] != cols["state_code"][0]  # the fault is in the recording
    # No torque left on the wheels: the drives themselves command zero.
    wait_until(lambda: all(d.torque_command() == 0.0 for d in daemon.robot.drives), 10.0,
               what="zero torque at the drives")
    daemon.robot.silence_drive(1, False)
    p = ctl(daemon, "faults")
    assert p.returncode == 0 and daemon.sup.fault.code.name in p.stdout and "latched" in p.stdout


def test_operator_habits(daemon, tmp_path):
    p = subprocess.run([SLIPCTL, "--version"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0 and p.stdout.startswith("slipctl ")
    # global options after the subcommand
    p = subprocess.run([SLIPCTL, "status", "--json", "--timeout", "2", "--socket",
                        str(daemon.socket)], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0 and json.loads(p.stdout)["state"] == "idle"
    p = ctl(daemon, "gains", "set")
    assert p.returncode == 2 and "needs at least one name=value" in p.stderr
    p = ctl(daemon, "faults")
    assert p.returncode == 0 and "no faults" in p.stdout
    p = ctl(daemon, "clear-errors")
    assert p.returncode == 0 and "none were latched" in p.stdout, p.stderr
    daemon.sup._warn("a warning an operator must see")
    p = ctl(daemon, "status")
    assert p.returncode == 0 and "a warning an operator must see" in p.stdout
    # a stale socket (nobody listens) says what is wrong
    import socket as so
    stale = tmp_path / "stale.sock"
    s = so.socket(so.AF_UNIX, so.SOCK_STREAM)
    s.bind(str(stale))
    s.close()
    p = subprocess.run([SLIPCTL, "--socket", str(stale), "status"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 3 and "is slipd running?" in p.stderr
