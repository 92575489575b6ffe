"""`slipd ros2-bridge`: the daemon as a ROS 2 base controller, over DDS.

A process of its own (a DDS stack and its threads stay out of the real-time
daemon's process), between the daemon's control socket and ROS 2:

- in: ``cmd_vel`` (TwistStamped or Twist) -> the daemon's velocity command,
  clamped to ``[limits] v_max_mps`` / ``w_max_radps``, with ``timeout_s =
  cmd_vel_timeout_s``: the daemon itself brakes to rest when commands stop
  coming, whether the publisher fell silent or this bridge died;
  ``initialpose`` (PoseWithCovarianceStamped) -> a position fix, its stamp
  mapped from ROS time (the system clock) to the daemon's clock, sigma from
  the covariance;
- services ``~/estop``, ``~/stop``, ``~/reset`` (std_srvs/srv/Trigger), each
  on its own connection to the daemon's control socket, so a stop never
  waits behind a velocity command;
- out, at ``publish_rate_hz``: ``odom`` (nav_msgs/msg/Odometry), ``/tf``
  (odom -> base_link), ``joint_states``; at ``diagnostics_rate_hz``:
  ``/diagnostics`` (state, fault and its help, drives, IMU, loop, traction,
  the bridge's own link to the daemon).

When the daemon goes away the bridge keeps publishing diagnostics that say
so (level ERROR), retries every ``reconnect_s`` and says when it is back.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from slipd.config import Config
from slipd.control.client import ControlClient, ControlError, DaemonUnreachable
from slipd.ros2 import messages as M
from slipd.ros2 import wire
from slipd.ros2.types import RosTypes

log = logging.getLogger("slipd.ros2")

SERVICES = ("estop", "stop", "reset")


@dataclass
class BridgeStats:
    """What the bridge did, for diagnostics and tests."""

    connected: bool = False
    reconnects: int = 0
    disconnects: int = 0
    last_error: str = ""
    cmd_vel_received: int = 0
    cmd_vel_sent: int = 0
    cmd_vel_stale: int = 0
    cmd_vel_rejected: int = 0
    last_rejection: str = ""
    fixes_sent: int = 0
    services_served: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SERVICES, 0))
    odom_published: int = 0
    diagnostics_published: int = 0
    # the last 200 stamped cmd_vel: the stamp's age when taken (DDS and the
    # wake-up) and the daemon's answer time [ms]
    cmd_vel_age_ms: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=200))
    cmd_vel_call_ms: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=200))


def stamp_s(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def command_of(msg: Any, stamped: bool, now_s: float, timeout_s: float, v_max_mps: float,
               w_max_radps: float) -> tuple[float, float] | None:
    """(v [m/s], w [rad/s]) of a Twist or TwistStamped (rosbags' message),
    clamped to the limits; None for a TwistStamped whose (non-zero) stamp is
    older than ``timeout_s`` on the ROS clock ``now_s``; ValueError if not finite."""
    if stamped:
        st = msg.header.stamp
        if (st.sec or st.nanosec) and now_s - stamp_s(st) > timeout_s:
            return None
        tw = msg.twist
    else:
        tw = msg
    v, w = float(tw.linear.x), float(tw.angular.z)
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f"cmd_vel not finite: linear.x {v!r}, angular.z {w!r}")
    return min(max(v, -v_max_mps), v_max_mps), min(max(w, -w_max_radps), w_max_radps)


class Bridge:
    """The DDS side and the socket side; :meth:`start`, :meth:`stop`."""

    def __init__(self, cfg: Config, socket_path: str | None = None,
                 ros_clock: Callable[[], float] = time.time) -> None:
        r = cfg.ros2
        self.cfg = cfg
        self.ros_clock = ros_clock
        self.types = RosTypes(r.distro)
        self.stats = BridgeStats()
        self._stop_evt = threading.Event()
        self._threads: list[threading.Thread] = []
        path = socket_path or cfg.socket.path
        self.socket_path = path
        # one connection per job: status, commands, stops (never behind a command)
        self._status = ControlClient(path, timeout_s=1.0)
        self._command = ControlClient(path, timeout_s=1.0, control=True)
        self._stops = ControlClient(path, timeout_s=1.0, control=True)
        self._status_lock = threading.Lock()
        self.last_status: dict[str, Any] | None = None
        self._status_ros_s = math.nan      # ROS time when last_status was taken
        self._wheel_angle = [0.0, 0.0]
        self._wheel_t: float | None = None
        if r.interface != wire.LOOPBACK:
            log.warning("ros2.interface = %r: DDS traffic leaves this machine on it "
                        "(multicast discovery; nothing is authenticated)", r.interface)
        self.domain, self.dp = wire.open_domain(r.domain_id, r.interface)
        self._build_endpoints()

    # -- DDS endpoints ------------------------------------------------------------
    def name(self, n: str) -> str:
        r = self.cfg.ros2
        return wire.resolve(n, r.namespace, r.node_name)

    def _topic(self, ros_name: str, ros_type: str) -> Any:
        from cyclonedds.topic import Topic

        return Topic(self.dp, wire.topic_name(ros_name), self.types.idl(ros_type),
                     qos=wire.qos_for(ros_name))

    def _writer(self, ros_name: str, ros_type: str) -> Any:
        from cyclonedds.pub import DataWriter

        return DataWriter(self.dp, self._topic(ros_name, ros_type), qos=wire.qos_for(ros_name))

    def _reader(self, ros_name: str, ros_type: str) -> Any:
        from cyclonedds.sub import DataReader

        return DataReader(self.dp, self._topic(ros_name, ros_type), qos=wire.qos_for(ros_name))

    def _build_endpoints(self) -> None:
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        r = self.cfg.ros2
        self.cmd_type = ("geometry_msgs/msg/TwistStamped" if r.cmd_vel_stamped
                         else "geometry_msgs/msg/Twist")
        self.names = {
            "cmd_vel": self.name(r.cmd_vel_topic), "initialpose": self.name(r.initialpose_topic),
            "odom": self.name(r.odom_topic), "tf": "/tf",
            "joint_states": self.name(r.joint_states_topic),
            "diagnostics": self.name(r.diagnostics_topic),
        }
        self.odom_w = self._writer(self.names["odom"], "nav_msgs/msg/Odometry")
        self.tf_w = (self._writer("/tf", "tf2_msgs/msg/TFMessage") if r.enable_odom_tf
                     else None)
        self.js_w = self._writer(self.names["joint_states"], "sensor_msgs/msg/JointState")
        self.diag_w = self._writer(self.names["diagnostics"],
                                   "diagnostic_msgs/msg/DiagnosticArray")
        self.cmd_r = self._reader(self.names["cmd_vel"], self.cmd_type)
        self.pose_r = self._reader(self.names["initialpose"],
                                   "geometry_msgs/msg/PoseWithCovarianceStamped")
        req_t, rep_t = self.types.service_types("std_srvs/srv/Trigger")
        self.reply_type = rep_t
        self.services: dict[str, tuple[Any, Any]] = {}
        q = wire.qos(10)
        for s in SERVICES:
            ros_name = self.name(f"~/{s}")
            rq, rr = wire.service_names(ros_name)
            self.names[s] = ros_name
            reader = DataReader(self.dp, Topic(self.dp, rq, req_t, qos=q), qos=q)
            writer = DataWriter(self.dp, Topic(self.dp, rr, rep_t, qos=q), qos=q)
            self.services[s] = (reader, writer)
        self.waitset = WaitSet(self.dp)
        any_state = SampleState.Any | ViewState.Any | InstanceState.Any
        # kept referenced: a condition nothing holds is collected
        self._conditions = [ReadCondition(rd, any_state) for rd in
                            (self.cmd_r, self.pose_r, *(v[0] for v in self.services.values()))]
        for c in self._conditions:
            self.waitset.attach(c)

    # -- life cycle ---------------------------------------------------------------
    def start(self) -> Bridge:
        for target, name in ((self._inputs, "ros2-inputs"), (self._outputs, "ros2-outputs")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        self._stop_evt.set()
        for t in self._threads:
            t.join(5.0)
        self._threads.clear()
        for c in (self._status, self._command, self._stops):
            c.close()

    def close(self) -> None:
        """Stop and delete the DDS entities (before the interpreter exits)."""
        self.stop()
        self._conditions.clear()
        self.waitset = None
        self.services.clear()
        self.odom_w = self.tf_w = self.js_w = self.diag_w = None
        self.cmd_r = self.pose_r = None
        self.dp = None
        self.domain = None

    # -- the socket side ------------------------------------------------------------
    def _call(self, client: ControlClient, cmd: str, **args: Any) -> Any:
        try:
            out = client.call(cmd, **args)
        except DaemonUnreachable as exc:
            client.close()
            self._link_lost(str(exc))
            raise
        return out

    def _link_lost(self, why: str) -> None:
        st = self.stats
        if st.connected:
            st.disconnects += 1
            log.warning("lost the daemon: %s", why)
        st.connected = False
        st.last_error = why

    def _link_up(self) -> None:
        st = self.stats
        if not st.connected:
            if st.disconnects:
                st.reconnects += 1
                log.info("daemon back at %s (reconnect %d)", self.socket_path, st.reconnects)
            st.connected = True

    def poll_status(self, full: bool = True) -> dict[str, Any] | None:
        """One status from the daemon (``full``: ``status``, else the few
        fields of ``odometry``); None when it is unreachable."""
        t0 = self.ros_clock()
        try:
            s = self._call(self._status, "status" if full else "odometry")
        except DaemonUnreachable:
            return None
        except ControlError as exc:
            self.stats.last_error = str(exc)
            return None
        t1 = self.ros_clock()
        self._link_up()
        with self._status_lock:
            self.last_status = s
            self._status_ros_s = 0.5 * (t0 + t1)
        return s

    def daemon_time(self, ros_s: float) -> float | None:
        """ROS time (the system clock) ``ros_s`` on the daemon's clock, from the
        last status's ``t_s`` and when it was taken; None before any status."""
        with self._status_lock:
            s, at = self.last_status, self._status_ros_s
        if s is None or "t_s" not in s or not math.isfinite(at):
            return None
        return float(s["t_s"]) + (ros_s - at)

    # -- inputs ---------------------------------------------------------------------
    def _inputs(self) -> None:
        from cyclonedds.util import duration

        while not self._stop_evt.is_set():
            self.waitset.wait(duration(milliseconds=100))
            try:
                self._serve_services()
                self._take_cmd_vel()
                self._take_initialpose()
            except Exception as exc:  # noqa: BLE001 - the thread must go on
                log.error("ROS 2 input: %s: %s", type(exc).__name__, exc)

    def _take_cmd_vel(self) -> None:
        samples = self.cmd_r.take(N=64)
        if not samples:
            return
        r = self.cfg.ros2
        self.stats.cmd_vel_received += len(samples)
        msg = self.types.from_dds(samples[-1], self.cmd_type)  # the newest counts
        taken = self.ros_clock()
        if r.cmd_vel_stamped and (msg.header.stamp.sec or msg.header.stamp.nanosec):
            self.stats.cmd_vel_age_ms.append((taken - stamp_s(msg.header.stamp)) * 1e3)
        try:
            vw = command_of(msg, r.cmd_vel_stamped, self.ros_clock(), r.cmd_vel_timeout_s,
                            self.cfg.limits.v_max_mps, self.cfg.limits.w_max_radps)
        except ValueError as exc:
            self.stats.cmd_vel_rejected += 1
            self.stats.last_rejection = str(exc)
            return
        if vw is None:
            self.stats.cmd_vel_stale += 1  # older than the timeout: as if not sent
            return
        v, w = vw
        s = self.last_status
        if v == 0.0 and w == 0.0 and (s is None or s.get("state") == "idle"):
            return  # a zero command does not arm an idle robot
        try:
            self._call(self._command, "velocity", v_mps=v, w_radps=w,
                       timeout_s=r.cmd_vel_timeout_s)
        except DaemonUnreachable:
            return
        except ControlError as exc:
            self.stats.cmd_vel_rejected += 1
            self.stats.last_rejection = str(exc)
            return
        self._link_up()
        self.stats.cmd_vel_sent += 1
        self.stats.cmd_vel_call_ms.append((self.ros_clock() - taken) * 1e3)

    def _take_initialpose(self) -> None:
        ros_type = "geometry_msgs/msg/PoseWithCovarianceStamped"
        for sample in self.pose_r.take(N=16):
            msg = self.types.from_dds(sample, ros_type)
            p = msg.pose.pose.position
            cov = msg.pose.covariance
            var = max(float(cov[0]), float(cov[7]))
            sigma = math.sqrt(var) if math.isfinite(var) and var > 0 else None
            st = msg.header.stamp
            t = self.daemon_time(stamp_s(st)) if (st.sec or st.nanosec) else None
            args: dict[str, Any] = {"x_m": float(p.x), "y_m": float(p.y)}
            if t is not None:
                args["t_s"] = t
            if sigma is not None:
                args["sigma_m"] = sigma
            try:
                self._call(self._command, "position_fix", **args)
            except (DaemonUnreachable, ControlError) as exc:
                self.stats.last_rejection = f"initialpose: {exc}"
                continue
            self.stats.fixes_sent += 1

    def _serve_services(self) -> None:
        for s, (reader, writer) in self.services.items():
            for req in reader.take(N=16):
                ok, text = True, ""
                try:
                    out = self._call(self._stops, s)
                    text = f"{s}: state {out.get('state', '?')}" if isinstance(out, dict) \
                        else f"{s}: done"
                except DaemonUnreachable as exc:
                    ok, text = False, f"{s}: daemon unreachable: {exc}"
                except ControlError as exc:
                    ok, text = False, f"{s}: {exc}"
                self.stats.services_served[s] += 1
                writer.write(self.reply_type(client_guid=req.client_guid,
                                             sequence_number=req.sequence_number,
                                             success=ok, message=text))

    # -- outputs --------------------------------------------------------------------
    def _outputs(self) -> None:
        r = self.cfg.ros2
        period = 1.0 / r.publish_rate_hz
        diag_period = 1.0 / r.diagnostics_rate_hz
        nxt = time.monotonic()
        next_diag = nxt
        next_try = nxt
        while not self._stop_evt.is_set():
            now = time.monotonic()
            s = None
            diag_due = now >= next_diag
            if self.stats.connected or now >= next_try:
                # the whole status only when diagnostics are due: it costs
                # the daemon's socket server several times odometry's share
                s = self.poll_status(full=diag_due)
                if s is None:
                    next_try = now + r.reconnect_s
            try:
                if s is not None:
                    self.publish_state(s)
                if diag_due:
                    self.publish_diagnostics(s)
                    next_diag += diag_period
                    if next_diag < now:
                        next_diag = now + diag_period
            except Exception as exc:  # noqa: BLE001 - the thread must go on
                log.error("ROS 2 output: %s: %s", type(exc).__name__, exc)
            nxt += period
            delay = nxt - time.monotonic()
            if delay < -period:
                nxt = time.monotonic()  # late by more than a period: no catching up
            elif delay > 0:
                self._stop_evt.wait(delay)

    def _header(self, stamp: float, frame: str) -> Any:
        return M.header(self.types, stamp, frame)

    def state_messages(self, s: dict[str, Any], stamp: float) -> dict[str, Any]:
        """odom, tf and joint_states (rosbags' message objects) of a status."""
        T, r = self.types, self.cfg.ros2
        pose, vel = s["pose"], s["velocity"]
        x, y, th = float(pose["x_m"]), float(pose["y_m"]), float(pose["theta_rad"])
        odom = M.odometry(T, r, stamp, x, y, th, float(vel["v_mps"]), float(vel["w_radps"]),
                          pose.get("sigma_m"))
        # wheel angles: the drives' encoders; where a drive gives none, the
        # rim speed integrated on the daemon's clock
        radius = self.cfg.robot.wheel_radius_m
        nu = [float(v) for v in s["wheels"]["nu_mps"]]
        t = float(s.get("t_s", stamp))
        dt = t - self._wheel_t if self._wheel_t is not None and t > self._wheel_t else 0.0
        self._wheel_t = t
        drives = s.get("drives") or []
        for i in range(2):
            enc = drives[i].get("wheel_angle_rad") if i < len(drives) else None
            self._wheel_angle[i] = (float(enc) if enc is not None
                                    else self._wheel_angle[i] + nu[i] / radius * dt)
        js = M.joint_state(T, r, stamp, self._wheel_angle, [n / radius for n in nu],
                           [float(v) for v in s["torque"]["tau_nm"]])
        return {"odom": odom, "tf": M.odom_tf(T, r, stamp, x, y, th), "joint_states": js}

    def publish_state(self, s: dict[str, Any]) -> None:
        with self._status_lock:
            stamp = self._status_ros_s
        m = self.state_messages(s, stamp)
        T = self.types
        self.odom_w.write(T.to_dds(m["odom"]))
        if self.tf_w is not None:
            self.tf_w.write(T.to_dds(m["tf"]))
        self.js_w.write(T.to_dds(m["joint_states"]))
        self.stats.odom_published += 1

    def diagnostics(self, s: dict[str, Any] | None, stamp: float) -> Any:
        """The DiagnosticArray (rosbags' message) of a status (None: no daemon)."""
        from slipd.ros2.diagnostics import diagnostic_array

        return diagnostic_array(self.types, s, self.stats, self._header(stamp, ""),
                                self.socket_path)

    def publish_diagnostics(self, s: dict[str, Any] | None) -> None:
        self.diag_w.write(self.types.to_dds(self.diagnostics(s, self.ros_clock())))
        self.stats.diagnostics_published += 1


__all__ = ["Bridge", "BridgeStats", "SERVICES", "command_of", "stamp_s"]
