"""`slipctl record FILE --ros2 DIR`: a rosbag2 directory (MCAP storage, CDR,
metadata.yaml) that rosbags' Reader opens, with odom, tf, joint_states and
diagnostics from the recording. No DDS: nothing goes on a network."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from polling import wait_until

pytest.importorskip("rosbags")

from hil.lockstep import heard_from, lockstep_rig  # noqa: E402
from slipd.control.handler import CommandHandler  # noqa: E402
from slipd.control.server import ControlServer  # noqa: E402
from slipd.supervisor import CommandError  # noqa: E402
from slipd.telemetry.recordings import read_recording  # noqa: E402

SLIPCTL = str(Path(sys.executable).parent / "slipctl")


@pytest.fixture
def daemon(tmp_path):
    with lockstep_rig("floor-a", seed=3, state_dir=str(tmp_path / "state")) as ls:
        path = tmp_path / "slipd.sock"
        server = ControlServer(path, CommandHandler(ls.sup, (CommandError,))).start()
        ls.start_background(speed=1.0)
        try:
            wait_until(lambda: heard_from(ls.sup), 10.0, what="drives heard from")
            yield ls, path
        finally:
            server.stop()
            ls.stop_background()


def test_record_ros2_writes_a_rosbag2_directory_rosbags_reads(daemon, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ls, sock = daemon
    ls.sup.set_velocity(0.3, 0.2, timeout_s=0)
    bag = tmp_path / "bag"
    p = subprocess.run([SLIPCTL, "--socket", str(sock), "record", str(tmp_path / "r.mcap"),
                        "--seconds", "1", "--ros2", str(bag)], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "rosbag2 (MCAP, CDR, jazzy)" in p.stdout
    assert (bag / "metadata.yaml").is_file()
    meta = (bag / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta
    assert list(bag.glob("*.mcap"))
    cols = read_recording(tmp_path / "r.mcap")["columns"]
    ts = get_typestore(Stores.ROS2_JAZZY)  # rosbags' own definitions read it back
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {"/odom": "nav_msgs/msg/Odometry", "/tf": "tf2_msgs/msg/TFMessage",
                         "/joint_states": "sensor_msgs/msg/JointState",
                         "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
        assert all(c.ext.serialization_format == "cdr" for c in reader.connections)
        got: dict[str, list] = {t: [] for t in types}
        stamps = []
        for conn, t_ns, raw in reader.messages():
            got[conn.topic].append(ts.deserialize_cdr(raw, conn.msgtype))
            stamps.append(t_ns)
    assert stamps == sorted(stamps)
    n = len(cols["t_s"])
    assert 900 <= n <= 1000
    assert abs(len(got["/odom"]) - n / 20) <= 1  # 50 Hz of a 1 kHz loop
    assert len(got["/tf"]) == len(got["/odom"]) == len(got["/joint_states"])
    assert 1 <= len(got["/diagnostics"]) <= 2
    o = got["/odom"][-1]
    assert o.header.frame_id == "odom" and o.child_frame_id == "base_link"
    k = (len(got["/odom"]) - 1) * 20
    assert o.pose.pose.position.x == pytest.approx(cols["x_m"][k])
    yaw = 2 * math.atan2(o.pose.pose.orientation.z, o.pose.pose.orientation.w)
    assert math.remainder(yaw - cols["theta_rad"][k], 2 * math.pi) == pytest.approx(0, abs=1e-9)
    assert o.twist.twist.linear.x == pytest.approx(0.3, abs=0.05)
    js = got["/joint_states"][-1]
    assert list(js.name) == ["left_wheel_joint", "right_wheel_joint"]
    assert np.all(js.velocity > 0)
    d = got["/diagnostics"][0]
    assert {s.name for s in d.status} >= {"slipd: state", "slipd: traction", "slipd: loop"}
    state = next(s for s in d.status if s.name == "slipd: state")
    assert state.message == "running"


def test_record_ros2_refuses_an_existing_directory(daemon, tmp_path):
    _, sock = daemon
    (tmp_path / "bag").mkdir()
    p = subprocess.run([SLIPCTL, "--socket", str(sock), "record", str(tmp_path / "r.mcap"),
                        "--seconds", "0.2", "--ros2", str(tmp_path / "bag")],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 1
    assert p.stderr.strip().splitlines()[-1].endswith("exists; rosbag2 writes a new directory")
