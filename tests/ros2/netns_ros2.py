"""Run inside a private network namespace (only loopback): the daemon on a
lockstep virtual robot stepped at real time with its control socket,
`slipd ros2-bridge` as a process of its own, and a ROS 2 peer that knows only
ROS 2's conventions (ros_peer: topic and type names, QoS, the service
framing) driving it over DDS. Prints one JSON line with what it measured.

Usage: python netns_ros2.py WORKDIR
Not a test module itself; tests/ros2/test_bridge.py runs it through
firmware_io.netns.run_isolated.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import ros_peer as R  # noqa: E402
from cyclonedds.core import Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.qos import Policy  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

from firmware_io.netns import loopback_only  # noqa: E402
from hil.lockstep import heard_from, lockstep_rig  # noqa: E402
from slipd.control.handler import CommandHandler  # noqa: E402
from slipd.control.server import ControlServer  # noqa: E402
from slipd.ros2.wire import open_domain  # noqa: E402
from slipd.supervisor import CommandError  # noqa: E402

DOMAIN = 7
# A second, not diff_drive_controller's 0.5 s: a bridge process starved
# for half a second on a loaded machine must not look like a silent cmd_vel.
CMD_TIMEOUT_S = 1.0


def qos(depth: int = 10) -> Qos:
    return Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
               Policy.History.KeepLast(depth), Policy.Durability.Volatile)


class Peer:
    """A ROS 2 participant: cmd_vel, initialpose and the services out; odom,
    tf, joint_states and diagnostics in."""

    def __init__(self) -> None:
        self.domain, self.dp = open_domain(DOMAIN)
        dp = self.dp
        self.cmd = DataWriter(dp, Topic(dp, "rt/cmd_vel", R.TwistStamped, qos=qos()), qos=qos())
        self.pose = DataWriter(dp, Topic(dp, "rt/initialpose", R.PoseWithCovarianceStamped,
                                         qos=qos()), qos=qos())
        self.odom = DataReader(dp, Topic(dp, "rt/odom", R.Odometry, qos=qos()), qos=qos(100))
        self.tf = DataReader(dp, Topic(dp, "rt/tf", R.TFMessage, qos=qos(100)), qos=qos(100))
        self.js = DataReader(dp, Topic(dp, "rt/joint_states", R.JointState, qos=qos()),
                             qos=qos(100))
        self.diag = DataReader(dp, Topic(dp, "rt/diagnostics", R.DiagnosticArray, qos=qos()),
                               qos=qos(100))
        self.srv = {}
        for s in ("estop", "stop", "reset"):
            rq = DataWriter(dp, Topic(dp, f"rq/slipd/{s}Request", R.TriggerRequest, qos=qos()),
                            qos=qos())
            rr = DataReader(dp, Topic(dp, f"rr/slipd/{s}Reply", R.TriggerResponse, qos=qos()),
                            qos=qos())
            self.srv[s] = (rq, rr)
        self.guid = 0x5EED0024
        self.seq = 0
        self.last_diag: dict[str, Any] = {}

    def matched(self) -> bool:
        return (self.cmd.get_publication_matched_status().current_count > 0
                and self.odom.get_subscription_matched_status().current_count > 0
                and all(w.get_publication_matched_status().current_count > 0
                        and r.get_subscription_matched_status().current_count > 0
                        for w, r in self.srv.values()))

    def send(self, v: float, w: float) -> None:
        self.cmd.write(R.TwistStamped(
            header=R.Header(stamp=R.stamp_now(time.time()), frame_id="base_link"),
            twist=R.Twist(linear=R.Vector3(x=v), angular=R.Vector3(z=w))))

    def call(self, s: str, timeout_s: float = 5.0) -> R.TriggerResponse:
        rq, rr = self.srv[s]
        self.seq += 1
        rq.write(R.TriggerRequest(client_guid=self.guid, sequence_number=self.seq))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for rep in rr.take(N=16):
                if rep.client_guid == self.guid and rep.sequence_number == self.seq:
                    return rep
            time.sleep(0.002)
        raise TimeoutError(f"no reply to ~/{s}")

    def diagnostics(self) -> dict[str, Any]:
        for arr in self.diag.take(N=100):
            for st in arr.status:
                self.last_diag[st.name] = {"level": st.level, "message": st.message,
                                           **{kv.key: kv.value for kv in st.values}}
        return self.last_diag

    def close(self) -> None:
        self.srv.clear()
        self.cmd = self.pose = self.odom = self.tf = self.js = self.diag = None
        self.dp = None
        self.domain = None


def wait(cond, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(what)
        time.sleep(0.01)


def start_bridge(cfg_path: Path) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "slipd.cli", "ros2-bridge", "--config",
                          str(cfg_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, cwd=cfg_path.parent)  # not the source tree
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if not line:
            raise RuntimeError(f"ros2-bridge exited: {p.stderr.read()}")
        if line.strip() == "ready":
            return p
    raise RuntimeError("ros2-bridge not ready")


def main(work: Path) -> dict[str, Any]:
    assert loopback_only(), "run me inside unshare -n"
    out: dict[str, Any] = {"cmd_timeout_s": CMD_TIMEOUT_S}
    with lockstep_rig("floor-a", seed=5, state_dir=str(work / "state")) as ls:
        sup, robot = ls.sup, ls.robot
        sock = work / "slipd.sock"
        server = ControlServer(sock, CommandHandler(sup, (CommandError,))).start()
        cfg = sup.cfg
        cfg_path = work / "bridge.toml"
        cfg_path.write_text(
            f'[socket]\npath = "{sock}"\n[state]\ndirectory = "{work / "state"}"\n'
            f"[robot]\nwheel_radius_m = {cfg.robot.wheel_radius_m!r}\n"
            f"[limits]\nv_max_mps = {cfg.limits.v_max_mps!r}\n"
            f"w_max_radps = {cfg.limits.w_max_radps!r}\n"
            f"[ros2]\ndomain_id = {DOMAIN}\ncmd_vel_timeout_s = {CMD_TIMEOUT_S}\n"
            "diagnostics_rate_hz = 10.0\n")
        period = 1.0 / cfg.loop.rate_hz
        # per robot step: sim time and the drives' torque commands
        torques: list[tuple[float, float, float]] = []
        path: list[tuple[float, float, float]] = []  # truth every 5 steps: (t, x, y)
        step0 = robot.step

        def step() -> None:
            step0()
            tr = robot.truth()
            tau = tr["tau_nm"]
            torques.append((ls.clock(), float(tau[0]), float(tau[1])))
            if len(torques) % 5 == 0:
                path.append((tr["t_monotonic_s"], tr["x_m"], tr["y_m"]))

        robot.step = step
        estop_at: list[float] = []
        estop0 = sup.estop

        def estop() -> dict[str, Any]:
            estop_at.append(ls.clock())
            return estop0()

        sup.estop = estop
        ls.start_background(speed=1.0)
        bridge = peer = None
        try:
            wait(lambda: heard_from(sup), 20, "drives heard from")
            bridge = start_bridge(cfg_path)
            peer = Peer()
            wait(peer.matched, 20, "DDS endpoints matched")

            # 1. a velocity profile: 0.4 m/s straight, then turning at 0.4 rad/s
            odom_err: list[float] = []
            sigma: list[float] = []

            def drive(v: float, w: float, seconds: float) -> None:
                """Publish (v, w) every 50 ms for ``seconds`` of the rig's
                (simulated) time: a loaded machine slows it, never shortens it."""
                t_end = ls.clock() + seconds
                wall_end = time.monotonic() + 20 * seconds
                while ls.clock() < t_end and time.monotonic() < wall_end:
                    peer.send(v, w)
                    for o in peer.odom.take(N=100):
                        # against the truth's path over the last second (the
                        # odom was published up to a period and a poll ago)
                        p = o.pose.pose.position
                        t_now = ls.clock()
                        recent = [q for q in path[-400:] if q[0] > t_now - 1.0]
                        odom_err.append(min(math.hypot(p.x - x, p.y - y) for _, x, y in recent))
                        sigma.append(math.sqrt(o.pose.covariance[0]))
                    time.sleep(0.05)

            drive(0.4, 0.0, 2.5)
            out["v_after_straight_mps"] = robot.truth()["v_mps"]
            tr = robot.truth()
            peer.pose.write(R.PoseWithCovarianceStamped(
                header=R.Header(stamp=R.stamp_now(time.time()), frame_id="odom"),
                pose=R.PoseWithCovariance(pose=R.Pose(position=R.Point(x=tr["x_m"],
                                                                       y=tr["y_m"])),
                                          covariance=[0.0025] + [0.0] * 6 + [0.0025]
                                          + [0.0] * 28)))
            drive(0.4, 0.4, 2.0)
            tr = robot.truth()
            out["w_after_turn_radps"] = tr["w_radps"]
            out["odom_samples"] = len(odom_err)
            out["odom_err_max_m"] = max(odom_err[len(odom_err) // 4:])
            out["odom_sigma_max_m"] = max(sigma)
            tfs = peer.tf.take(N=100)
            out["tf_frames"] = sorted({(t.header.frame_id, t.child_frame_id)
                                       for m in tfs for t in m.transforms})
            time.sleep(0.3)  # a diagnostics period (10 Hz here)
            bd = peer.diagnostics().get("slipd: bridge", {})
            out["fixes_sent"] = bd.get("fixes_sent")
            out["cmd_vel_split_ms"] = {k: bd.get(k) for k in (
                "cmd_vel_age_ms_p50", "cmd_vel_age_ms_p99", "cmd_vel_call_ms_p50",
                "cmd_vel_call_ms_p99")}

            # 2. cmd_vel falls silent: brakes to rest, not latched
            v0 = robot.truth()["v_mps"]
            wait(lambda: abs(robot.truth()["v_mps"]) < 0.01 and abs(robot.truth()["w_radps"])
                 < 0.02, 10, "at rest after silence")
            t_rest = ls.clock()
            time.sleep(0.3)  # at rest: the wheel angles the bridge last published hold
            js = peer.js.take(N=200)
            out["joint_names"] = list(js[-1].name) if js else []
            out["joint_angle_rad"] = list(js[-1].position) if js else []
            out["truth_wheel_angle_rad"] = [float(a) for a in robot.truth()["wheel_angle_rad"]]
            out["silent_v0_mps"] = v0
            out["silent_stop_s"] = t_rest - sup.loop._vel.t_s
            out["silent_state"] = sup.state.value
            out["silent_fault"] = None if sup.fault is None else str(sup.fault)
            out["timed_out_flag"] = bool(sup.loop.telemetry.command_timed_out)
            out["decel_mps2"] = min(cfg.limits.d_max_mps2, sup.loop.floor_decel_mps2())

            # 3. ~/estop while moving; ~/reset; moving again
            drive(0.4, 0.0, 1.5)
            n0 = len(torques)
            rep = peer.call("estop")
            out["estop_reply"] = [bool(rep.success), rep.message]
            t_e = estop_at[-1]
            wait(lambda: torques[-1][0] > t_e + 0.05, 10, "the rig stepped past the estop")
            zero = next((t for t, a, b in torques[n0:] if t >= t_e and a == 0.0 and b == 0.0),
                        None)
            out["estop_to_zero_torque_s"] = None if zero is None else zero - t_e
            out["loop_period_s"] = period
            out["estop_state"] = sup.state.value
            # An estop is category 0: an ODrive robot coasts, and reset is
            # refused until it stands.
            rep = peer.call("reset")
            out["reset_while_moving_reply"] = [bool(rep.success), rep.message]
            wait(lambda: sup.loop.moving_s() is None, 40, "at rest after the estop")
            rep = peer.call("reset")
            out["reset_reply"] = [bool(rep.success), rep.message]
            wait(lambda: sup.state.value == "idle", 10, "idle after reset")
            drive(0.3, 0.0, 1.5)
            out["v_after_reset_mps"] = robot.truth()["v_mps"]

            # 4. the bridge killed with SIGKILL while moving: the daemon brakes
            bridge.send_signal(signal.SIGKILL)
            bridge.wait(5)
            out["kill_v0_mps"] = robot.truth()["v_mps"]
            wait(lambda: abs(robot.truth()["v_mps"]) < 0.01, 10, "at rest after SIGKILL")
            out["kill_stop_s"] = ls.clock() - sup.loop._vel.t_s
            out["kill_state"] = sup.state.value

            # 5. the daemon's socket goes away and comes back: the bridge reconnects
            bridge = start_bridge(cfg_path)
            wait(lambda: peer.diagnostics().get("slipd: bridge", {}).get("connected")
                 == "True", 20, "bridge connected")
            server.stop()
            wait(lambda: peer.diagnostics().get("slipd: bridge", {}).get("connected")
                 == "False", 20, "bridge says disconnected")
            out["disconnected_diag"] = peer.diagnostics()["slipd: bridge"]
            server = ControlServer(sock, CommandHandler(sup, (CommandError,))).start()
            wait(lambda: peer.diagnostics().get("slipd: bridge", {}).get("reconnects")
                 == "1", 20, "bridge says reconnected")
            out["reconnected_diag"] = peer.diagnostics()["slipd: bridge"]
            drive(0.3, 0.0, 1.5)
            out["v_after_reconnect_mps"] = robot.truth()["v_mps"]
            d = peer.diagnostics()
            out["diag_names"] = sorted(d)
            out["estimator_fixes_used"] = sup.status()["estimation"]["fixes_used"]

            # 6. Humble's cmd_vel (Twist, not stamped) from a participant of its own
            bridge.send_signal(signal.SIGTERM)
            bridge.wait(10)
            # The Jazzy bridge's reader leaves discovery (at once when it
            # deleted its participant, at the lease's end otherwise) before
            # the Humble one is asked not to match the stamped writer.
            wait(lambda: peer.cmd.get_publication_matched_status().current_count == 0, 30,
                 "the Jazzy bridge gone from discovery")
            humble = work / "humble.toml"
            humble.write_text(cfg_path.read_text().replace(
                "[ros2]\n", '[ros2]\ndistro = "humble"\ncmd_vel_stamped = false\n'))
            bridge = start_bridge(humble)
            dp2 = DomainParticipant(DOMAIN)
            tw = DataWriter(dp2, Topic(dp2, "rt/cmd_vel", R.Twist, qos=qos()), qos=qos())
            wait(lambda: tw.get_publication_matched_status().current_count > 0, 20,
                 "Twist cmd_vel matched")
            t_end = ls.clock() + 1.5
            while ls.clock() < t_end:
                tw.write(R.Twist(linear=R.Vector3(x=0.25), angular=R.Vector3(z=0.0)))
                time.sleep(0.05)
            out["v_humble_twist_mps"] = robot.truth()["v_mps"]
            out["humble_bridge_matched_stamped"] = \
                peer.cmd.get_publication_matched_status().current_count
            tw = None
            del dp2
        finally:
            if bridge is not None and bridge.poll() is None:
                bridge.send_signal(signal.SIGTERM)
                try:
                    bridge.wait(10)
                except subprocess.TimeoutExpired:
                    bridge.kill()
            if peer is not None:
                peer.close()
            server.stop()
            ls.stop_background()
    return out


if __name__ == "__main__":
    work = Path(sys.argv[1])
    work.mkdir(parents=True, exist_ok=True)
    os.environ.pop("CYCLONEDDS_URI", None)
    result: dict[str, Any] = {}
    try:
        result = main(work)
    except Exception as exc:  # noqa: BLE001 - reported to the test as JSON
        result["error"] = f"{type(exc).__name__}: {exc}"
    print(json.dumps(result))
