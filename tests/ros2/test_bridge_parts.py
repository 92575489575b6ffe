"""The bridge's parts that need no network: cmd_vel to a velocity command,
diagnostics of a status, the command line's refusals, [ros2]'s checks."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")

from slipd import config  # noqa: E402
from slipd.ros2.bridge import BridgeStats, command_of  # noqa: E402
from slipd.ros2.diagnostics import ERROR, OK, STALE, diagnostic_array  # noqa: E402
from slipd.ros2.messages import header, odometry, yaw_of  # noqa: E402
from slipd.ros2.types import RosTypes  # noqa: E402

SLIPD = str(Path(sys.executable).parent / "slipd")
T = RosTypes("jazzy")


def _twist(v: float, w: float):
    V3 = "geometry_msgs/msg/Vector3"
    return T.msg("geometry_msgs/msg/Twist", linear=T.msg(V3, x=v, y=0.0, z=0.0),
                 angular=T.msg(V3, x=0.0, y=0.0, z=w))


def _stamped(v: float, w: float, stamp_s: float):
    return T.msg("geometry_msgs/msg/TwistStamped", header=header(T, stamp_s, "base_link"),
                 twist=_twist(v, w))


def test_cmd_vel_is_clamped_to_the_limits():
    assert command_of(_twist(0.3, -0.2), False, 0.0, 0.5, 1.0, 2.0) == (0.3, -0.2)
    assert command_of(_twist(5.0, -9.0), False, 0.0, 0.5, 1.0, 2.0) == (1.0, -2.0)
    assert command_of(_stamped(-3.0, 0.0, 100.0), True, 100.1, 0.5, 1.0, 2.0) == (-1.0, 0.0)


def test_a_stale_stamped_command_is_not_taken():
    assert command_of(_stamped(0.3, 0.0, 100.0), True, 100.6, 0.5, 1.0, 2.0) is None
    # an unset stamp (0) is not judged by age
    assert command_of(_stamped(0.3, 0.0, 0.0), True, 1e9, 0.5, 1.0, 2.0) == (0.3, 0.0)


def test_a_non_finite_command_is_refused():
    with pytest.raises(ValueError, match="not finite"):
        command_of(_twist(math.nan, 0.0), False, 0.0, 0.5, 1.0, 2.0)
    with pytest.raises(ValueError, match="not finite"):
        command_of(_twist(0.0, math.inf), False, 0.0, 0.5, 1.0, 2.0)


def _by_name(arr) -> dict:
    return {s.name: s for s in arr.status}


def test_diagnostics_of_a_fault_carry_its_help_line():
    s = {"state": "fault", "mode": "velocity",
         "fault": {"code": 30, "name": "IMU_STALE", "reason": "no IMU data for 0.2 s"},
         "drives": [{"name": "left", "errors": 0, "error_names": []}],
         "imu": {"present": True, "degraded": True}, "loop": {"rate_hz": 1000.0, "alive": True},
         "traction": {"mu_hat": [0.4, 0.5], "confidence": [0.9, 0.8], "sliding": [False, True]},
         "wheels": {"slip": [0.01, 0.2], "slip_mean": 0.1}}
    st = BridgeStats(connected=True)
    d = _by_name(diagnostic_array(T, s, st, header(T, 1.0, ""), "/run/slipd/slipd.sock"))
    state = d["slipd: state"]
    assert state.level == ERROR
    assert "IMU_STALE" in state.message and "no IMU data" in state.message
    values = {kv.key: kv.value for kv in state.values}
    from slipd.fault_help import FAULT_HELP

    assert values["fault_help"] == FAULT_HELP["IMU_STALE"].action
    tr = {kv.key: kv.value for kv in d["slipd: traction"].values}
    assert tr["mu_hat_left"] == "0.4" and tr["confidence_right"] == "0.8"
    assert d["slipd: traction"].message == "a wheel slides"
    assert d["slipd: bridge"].level == OK


def test_diagnostics_without_a_daemon_say_so():
    st = BridgeStats(connected=False, last_error="no slipd socket at /x")
    d = _by_name(diagnostic_array(T, None, st, header(T, 1.0, ""), "/x"))
    assert d["slipd: bridge"].level == ERROR and "no slipd socket" in d["slipd: bridge"].message
    assert d["slipd: state"].level == STALE


def test_odometry_message():
    r = config.Config().ros2
    o = odometry(T, r, 12.25, 1.0, -2.0, 0.7, 0.4, 0.1, 0.005)
    assert o.header.frame_id == "odom" and o.child_frame_id == "base_link"
    assert o.header.stamp.sec == 12 and o.header.stamp.nanosec == 250_000_000
    assert yaw_of(o.pose.pose.orientation) == pytest.approx(0.7)
    assert o.pose.covariance[0] == pytest.approx(0.005 ** 2) == o.pose.covariance[7]
    assert o.pose.covariance[35] == pytest.approx(r.yaw_sigma_rad ** 2)
    assert o.twist.twist.linear.x == 0.4 and o.twist.twist.angular.z == 0.1


@pytest.mark.parametrize("doc, key, words", [
    ({"ros2": {"distro": "iron"}}, "ros2.distro", ["'iron'", "'jazzy'", "'humble'"]),
    ({"ros2": {"publish_rate_hz": 0}}, "ros2.publish_rate_hz", ["(0, 1000]"]),
    ({"ros2": {"cmd_vel_timeout_s": -1}}, "ros2.cmd_vel_timeout_s", ["(0, 60]"]),
    ({"ros2": {"domain_id": 300}}, "ros2.domain_id", ["[0, 232]"]),
    ({"ros2": {"bogus": 1}}, "ros2.bogus", ["unknown key", "cmd_vel_topic"]),
])
def test_ros2_section_is_checked(doc, key, words):
    with pytest.raises(config.ConfigError) as e:
        config.from_dict(doc)
    assert e.value.key == key
    for w in words:
        assert w in str(e.value)


def test_the_command_refuses_a_bad_configuration_in_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[ros2]\ninterface = "lo"\nnamespace = 3\n')
    p = subprocess.run([SLIPD, "ros2-bridge", "--config", str(bad)], capture_output=True,
                       text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "ros2.namespace" in lines[0]


def test_the_bridge_runs_with_writable_executable_memory_refused(tmp_path):
    """systemd/slipd-ros2-bridge.service sets MemoryDenyWriteExecute=yes:
    the bridge (cyclonedds, its ctypes) opens DDS and runs under the kernel's
    PR_SET_MDWE, which refuses the same mappings."""
    import json
    import sys
    from pathlib import Path

    from firmware_io.netns import run_isolated, unshare_available

    ok, why = unshare_available()
    if not ok:
        pytest.skip(why)
    script = Path(__file__).with_name("mdwe_bridge.py")
    proc = run_isolated([sys.executable, str(script), str(tmp_path / "run")], timeout_s=60,
                        cwd=str(tmp_path))
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, proc.stderr[-2000:]
    res = json.loads(lines[-1])
    if "skip" in res:
        pytest.skip(res["skip"])
    assert res["wx_refused"] is True  # the restriction is on
    assert res["rc"] == 0, proc.stderr[-2000:]
    assert "ready" in proc.stdout.splitlines()
