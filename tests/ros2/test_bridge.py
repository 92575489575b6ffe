"""`slipd ros2-bridge` against the virtual robot, in a private network
namespace (only loopback): the daemon in lockstep stepped at real time with
its control socket, the bridge as a process of its own, and a ROS 2 peer
that knows only ROS 2's conventions (tests/ros2/ros_peer.py). One run of
tests/ros2/netns_ros2.py (about 20 s) measures; the tests below judge.

Figures of one run (2-core machine, load average 11): at 0.40 m/s and
0.40 rad/s as commanded; odom within 5.7 mm of the truth's path (its sigma
5.1 mm); a silent cmd_vel at rest 1.80 s after the daemon took the last
command (1.0 s timeout here, 0.41 s of braking at 1 m/s^2, settling);
~/estop's zero torque 1 ms (one loop period) after the daemon got it; a
SIGKILLed bridge: at rest 1.30 s after the last command (0.27 m/s)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")

from firmware_io.netns import run_isolated, unshare_available  # noqa: E402

SCRIPT = Path(__file__).with_name("netns_ros2.py")
SETTLE_S = 0.5  # from the reference at rest to the body below 0.01 m/s


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> dict:
    ok, why = unshare_available()
    if not ok:
        pytest.skip(why)
    work = tmp_path_factory.mktemp("ros2")
    proc = run_isolated([sys.executable, str(SCRIPT), str(work / "run")], timeout_s=240,
                        cwd=str(work))
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"no result; stderr:\n{proc.stderr[-3000:]}"
    out = json.loads(lines[-1])
    assert "error" not in out, f"{out['error']}\nstderr:\n{proc.stderr[-3000:]}"
    return out


def test_the_robot_follows_cmd_vel(run):
    assert run["v_after_straight_mps"] == pytest.approx(0.4, abs=0.03)
    assert run["w_after_turn_radps"] == pytest.approx(0.4, abs=0.04)


def test_odom_agrees_with_the_truth_within_the_estimators_bounds(run):
    assert run["odom_samples"] > 100  # 50 Hz over 4.5 s, drained every 50 ms
    assert 0 < run["odom_sigma_max_m"] < 0.05
    assert run["odom_err_max_m"] <= 3 * run["odom_sigma_max_m"] + 0.005, run


def test_tf_joint_states_and_initialpose(run):
    assert run["tf_frames"] == [["odom", "base_link"]]
    assert run["joint_names"] == ["left_wheel_joint", "right_wheel_joint"]
    for got, truth in zip(run["joint_angle_rad"], run["truth_wheel_angle_rad"], strict=True):
        assert got == pytest.approx(truth, rel=0.02, abs=0.05)  # at rest
    assert run["fixes_sent"] == "1"  # the initialpose reached the daemon as a fix


def test_diagnostics_time_the_cmd_vel_path(run):
    """The bridge says how old a stamped cmd_vel was when it took it (DDS,
    the wake-up) and how long the daemon took to answer it."""
    split = {k: float(v) for k, v in run["cmd_vel_split_ms"].items()}
    assert 0 <= split["cmd_vel_age_ms_p50"] <= split["cmd_vel_age_ms_p99"]
    assert 0 < split["cmd_vel_call_ms_p50"] <= split["cmd_vel_call_ms_p99"]


def _braking_bound_s(run, v0: float) -> float:
    return run["cmd_timeout_s"] + abs(v0) / run["decel_mps2"] + SETTLE_S


def test_a_silent_cmd_vel_stops_the_robot_unlatched(run):
    assert run["timed_out_flag"] is True
    assert run["silent_stop_s"] <= _braking_bound_s(run, run["silent_v0_mps"]), run
    assert run["silent_state"] == "running" and run["silent_fault"] is None


def test_estop_service_stops_within_one_loop_period(run):
    assert run["estop_reply"] == [True, "estop: state estop"]
    assert run["estop_state"] == "estop"
    assert run["estop_to_zero_torque_s"] is not None
    assert run["estop_to_zero_torque_s"] <= run["loop_period_s"] + 1e-9
    assert run["reset_while_moving_reply"][0] is False
    assert "moving" in run["reset_while_moving_reply"][1]
    assert run["reset_reply"] == [True, "reset: state idle"]
    assert run["v_after_reset_mps"] > 0.2  # cmd_vel arms and drives again


def test_a_bridge_killed_with_sigkill_leaves_the_robot_braking_to_rest(run):
    assert run["kill_v0_mps"] > 0.2
    assert run["kill_stop_s"] <= _braking_bound_s(run, run["kill_v0_mps"]), run
    assert run["kill_state"] == "running"


def test_the_bridge_survives_the_daemon_going_away(run):
    down, up = run["disconnected_diag"], run["reconnected_diag"]
    assert down["level"] == 2 and down["connected"] == "False"
    assert "no daemon at" in down["message"]
    assert up["level"] == 0 and up["reconnects"] == "1"
    assert "reconnected 1 times" in up["message"]
    assert run["v_after_reconnect_mps"] > 0.2
    assert run["diag_names"] == ["slipd: bridge", "slipd: drives", "slipd: imu",
                                 "slipd: loop", "slipd: state", "slipd: traction"]


def test_humbles_unstamped_twist(run):
    """cmd_vel_stamped = false, distro humble: a Twist drives it, and the
    Jazzy peer's TwistStamped writer does not match it (another type)."""
    assert run["v_humble_twist_mps"] == pytest.approx(0.25, abs=0.03)
    assert run["humble_bridge_matched_stamped"] == 0
