"""VirtualRobot: host clients (ODriveAxis, WitImuClient) against the virtual robot.

In-process tests run on python-can's ``virtual`` bus with unique channels.
The cross-process test runs ``slipd virtual-robot`` in a subprocess over
``udp_multicast``, only inside a private network namespace whose only
interface is loopback (``unshare -n``); it is skipped where that is not
permitted. Rates, ages and fault effects are asserted in lockstep (the robot
and the host clients on one simulated clock: LockstepHost); the tests left on
the wall clock have generous tolerances: the machine may be loaded.
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from polling import wait_until

# Bind the installed slipd at collection time: test_bench_io loads bench/io.py,
# which puts the source checkout first on sys.path, and a later first import
# of slipd would then find the source tree (no compiled core).
import slipd  # noqa: F401
from firmware_io.netns import loopback_only, run_isolated, unshare_available

ROOT = Path(__file__).resolve().parents[2]
INNER_ENV = "SLIPD_VR_NETNS_INNER"
GEAR = 20.0
RADIUS_M = 0.0625

# --------------------------------------------------------------------------
# lockstep: the robot and the host clients on one simulated clock


class LockstepHost:
    """A lockstep VirtualRobot (no thread) and host ODriveAxis clients on one
    SimClock: step() advances one robot period and delivers the robot's
    frames to the host. Rates, ages and fault effects are then exact."""

    def __init__(self, **robot_kwargs) -> None:
        import can

        from firmware_io.clock import SimClock
        from firmware_io.odrive.client import ODriveAxis
        from firmware_io.poller import BusPoller
        from hil import VirtualRobot

        self.clock = SimClock()
        channel = f"vr-ls-{uuid.uuid4().hex}"
        self.robot = VirtualRobot(can_channel=channel, clock=self.clock, lockstep=True,
                                  **robot_kwargs).start()
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.poller = BusPoller(self.bus)
        self.axes = tuple(ODriveAxis(self.bus, node, GEAR, RADIUS_M, notifier=self.poller,
                                     clock=self.clock) for node in (0, 1))
        self.period_ns = int(round(1e9 / self.robot.rate_hz))

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.clock.advance_ns(self.period_ns)
            self.robot.step()
            self.poller.poll()

    def run_for(self, seconds: float) -> None:
        self.step(int(round(seconds * 1e9 / self.period_ns)))

    def close(self) -> None:
        for a in self.axes:
            a.close()
        self.bus.shutdown()
        self.robot.stop()


@pytest.fixture
def ls_host() -> Iterator[Callable[..., LockstepHost]]:
    made: list[LockstepHost] = []

    def make(**robot_kwargs) -> LockstepHost:
        h = LockstepHost(**robot_kwargs)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


# --------------------------------------------------------------------------
# helpers


def wait_for(predicate: Callable[[], object], timeout: float = 3.0, period: float = 0.002):
    return wait_until(predicate, timeout, period)


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def feed(axes, torques, duration_s: float, period_s: float = 0.005, each=None) -> None:
    """Send wheel torques every period for duration_s (feeds the watchdogs)."""
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        for axis, tau in zip(axes, torques, strict=False):
            axis.set_wheel_torque(tau)
        if each is not None:
            each()
        time.sleep(period_s)


def arm(axes, timeout: float = 3.0) -> None:
    from firmware_io.drivers import DriveStatus

    for axis in axes:
        axis.clear_errors()
        axis.arm()
    wait_for(lambda: all(a.snapshot().status is DriveStatus.ARMED for a in axes), timeout)


def first_heartbeat(axis, pred, since: float, timeout: float):
    """(receive time, heartbeat) of the first heartbeat after ``since`` matching pred."""
    t = since
    deadline = time.monotonic() + timeout
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0 or not axis.wait_for("heartbeat", remaining, newer_than=t):
            pytest.fail(f"no matching heartbeat from node {axis.node_id} within {timeout} s")
        raw = axis.raw_snapshot()
        t = raw.received_at["heartbeat"]
        if pred(raw.heartbeat):
            return t, raw.heartbeat


class Host:
    """Host side: one bus, two ODriveAxis clients (shared Notifier)."""

    def __init__(self, interface: str, channel: str) -> None:
        from firmware_io.bus import open_bus
        from firmware_io.odrive.client import ODriveAxis

        self.bus = open_bus(interface, channel)
        self.axes = tuple(ODriveAxis(self.bus, n, GEAR, RADIUS_M) for n in (0, 1))

    def close(self) -> None:
        for axis in self.axes:
            try:
                axis.disarm()
            except Exception:
                pass
            axis.close()
        self.bus.shutdown()


@pytest.fixture
def rig() -> Iterator[Callable[..., tuple]]:
    """rig(**robot_kwargs) -> (robot, host) on a fresh virtual channel."""
    from hil import VirtualRobot

    made: list[tuple] = []

    def make(**kwargs) -> tuple:
        channel = f"vr-{uuid.uuid4().hex}"
        kwargs.setdefault("floor", "floor-a")
        # Longer than the 0.1 s default so that a stalled test thread on a
        # loaded machine does not trip it (the watchdog test sets its own).
        kwargs.setdefault("watchdog_timeout_s", 0.5)
        robot = VirtualRobot(can_interface="virtual", can_channel=channel, **kwargs)
        host = Host("virtual", channel)
        made.append((robot, host))
        robot.start()
        return robot, host

    yield make
    for robot, host in made:
        host.close()
        robot.stop()


@pytest.fixture
def imu_client() -> Iterator[Callable[[str], object]]:
    from firmware_io.imu.client import WitImuClient

    clients = []

    def make(path: str):
        c = WitImuClient(path, 921600, reconnect_interval_s=0.05).open()
        clients.append(c)
        return c

    yield make
    for c in clients:
        c.close()


# --------------------------------------------------------------------------
# in-process


def test_api_and_defaults(rig):
    from hil import VirtualODrive, VirtualWitImu

    robot, host = rig(floor="ice-patch")
    assert robot.node_ids == (0, 1)
    assert robot.gear_ratio == 20.0 and robot.wheel_radius_m == 0.0625
    left, right = robot.drives
    assert isinstance(left, VirtualODrive) and isinstance(right, VirtualODrive)
    assert (left.node_id, right.node_id) == (0, 1)
    assert left.bus is right.bus  # one bus object (one receive thread) for both drives
    assert isinstance(robot.imu, VirtualWitImu)
    assert os.path.islink(robot.imu_path)
    assert os.path.realpath(robot.imu_path).startswith("/dev/pts/")
    assert left.state().watchdog_enabled and right.state().watchdog_enabled
    truth = robot.truth()
    for key in ("t_s", "x_m", "y_m", "theta_rad", "v_mps", "w_radps"):
        assert isinstance(truth[key], float)
    for key in ("wheel_omega_radps", "slip", "mu_available"):
        assert truth[key].shape == (2,)
    assert truth["mu_available"][0] > 1.0  # dry at the origin
    wait_for(lambda: robot.stats()["steps"] > 50)
    stats = robot.stats()
    assert stats["running"] and stats["error"] == ""
    assert {"steps", "overruns", "frames_sent"} <= set(stats)
    assert stats["frames_sent"] > 0

    robot.reset(2.5, 0.5, 1.0)  # inside the icy strip
    truth = robot.truth()
    assert (truth["x_m"], truth["y_m"], truth["theta_rad"]) == pytest.approx((2.5, 0.5, 1.0))
    assert truth["mu_available"][0] < 0.1
    with pytest.raises(IndexError):
        robot.silence_drive(2)
    with pytest.raises(ValueError):
        robot.force_drive_error(0, "NOT_AN_ERROR")


def test_invalid_configuration():
    from firmware_io.netns import MulticastIsolationError
    from hil.robot import VirtualRobot

    with pytest.raises(ValueError):
        VirtualRobot(floor="floor-z", can_channel=f"vr-{uuid.uuid4().hex}")
    with pytest.raises(ValueError):
        VirtualRobot(position_rate_hz=2000.0, can_channel=f"vr-{uuid.uuid4().hex}")
    if not loopback_only():
        with pytest.raises(MulticastIsolationError):
            VirtualRobot(can_interface="udp_multicast", can_channel="239.74.163.2")


def test_context_manager_cleans_up():
    from hil import VirtualRobot

    with VirtualRobot(floor="floor-b", can_channel=f"vr-{uuid.uuid4().hex}") as robot:
        link = robot.imu_path
        assert robot.running
        for drive in robot.drives:  # the default watchdog
            st = drive.state()
            assert st.watchdog_enabled and st.watchdog_timeout_s == pytest.approx(0.1)
        wait_for(lambda: robot.stats()["steps"] > 10)
    assert not robot.running and not os.path.lexists(link)
    with pytest.raises(RuntimeError):
        robot.start()


def test_straight_acceleration_and_encoders_match_truth(rig):
    robot, host = rig(floor="floor-a")
    arm(host.axes)
    x0 = robot.truth()["x_m"]
    feed(host.axes, (3.0, 3.0), 0.8)
    truth = robot.truth()
    states = [d.state() for d in robot.drives]
    assert truth["x_m"] > x0 + 0.15 and truth["v_mps"] > 0.4, (truth, states)
    assert abs(truth["y_m"]) < 0.02 and abs(truth["theta_rad"]) < 0.03
    # Encoder estimates (1 kHz, motor side) -> rim speed vs truth, while
    # still driving: sample pairs back to back.
    errors = []
    angle_errors = []

    def sample() -> None:
        t = robot.truth()
        for i, axis in enumerate(host.axes):
            s = axis.snapshot()
            errors.append(abs(s.rim_speed_m_s - t["wheel_omega_radps"][i] * RADIUS_M))
            angle_errors.append(abs(s.wheel_angle_rad - t["wheel_angle_rad"][i]))

    feed(host.axes, (1.0, 1.0), 0.3, each=sample)
    med, worst = statistics.median(errors), max(errors)
    print(f"encoder rim speed vs truth: median {med * 1e3:.2f} mm/s, max {worst * 1e3:.2f} mm/s"
          f" over {len(errors)} samples; angle median {statistics.median(angle_errors):.4f} rad")
    assert med < 0.01 and worst < 0.1
    assert statistics.median(angle_errors) < 0.05
    assert truth["v_mps"] == pytest.approx(
        (host.axes[0].snapshot().rim_speed_m_s + host.axes[1].snapshot().rim_speed_m_s) / 2,
        abs=0.1,
    )


def test_imu_yaw_follows_truth(rig, imu_client):
    robot, host = rig(floor="floor-a")
    imu = imu_client(robot.imu_path)
    wait_for(lambda: imu.snapshot().age("angle") < 0.1)
    arm(host.axes)
    yaw_err, rate_err = [], []

    def sample() -> None:
        s = imu.snapshot()
        t = robot.truth()
        age = s.age("angle")
        if age > 0.05:
            return
        expected = t["theta_rad"] - t["w_radps"] * age  # truth when the packet left
        yaw_err.append(abs(wrap(s.yaw_rad - expected)))
        rate_err.append(abs(s.yaw_rate_rad_s - t["w_radps"]))

    feed(host.axes, (-3.0, 3.0), 1.0, each=sample)  # spin in place, left
    truth = robot.truth()
    assert truth["w_radps"] > 0.5 and abs(truth["x_m"]) < 0.05
    assert len(yaw_err) > 50
    print(f"IMU yaw vs truth: median {statistics.median(yaw_err):.4f} rad, max "
          f"{max(yaw_err):.4f} rad; rate median {statistics.median(rate_err):.4f} rad/s")
    assert statistics.median(yaw_err) < 0.02 and max(yaw_err) < 0.15
    assert statistics.median(rate_err) < 0.05


def test_watchdog_idles_both_axes(rig):
    from firmware_io.odrive.codec import AxisState, ODriveError

    robot, host = rig(floor="floor-a", watchdog_timeout_s=0.2, heartbeat_period_s=0.05)
    arm(host.axes)
    feed(host.axes, (2.0, 2.0), 0.3)
    assert all(d.torque_command() > 0 for d in robot.drives)
    t_last = max(a.raw_snapshot().last_input_at for a in host.axes)
    delays = []
    for axis in host.axes:
        t_hb, hb = first_heartbeat(
            axis, lambda h: h.axis_state == AxisState.IDLE, t_last, timeout=2.0
        )
        assert hb.axis_error & ODriveError.WATCHDOG_TIMER_EXPIRED
        delays.append(t_hb - t_last)
    expired = [d.state().watchdog_expired_at - d.state().last_feed_at for d in robot.drives]
    print(f"watchdog: expired {expired[0] * 1e3:.1f}/{expired[1] * 1e3:.1f} ms after the last "
          f"feed; host saw IDLE after {delays[0] * 1e3:.1f}/{delays[1] * 1e3:.1f} ms")
    for e in expired:
        assert 0.2 <= e < 0.2 + 0.1
    for d in delays:
        assert 0.2 <= d < 0.2 + 0.05 + 0.15  # timeout + one heartbeat period + slack
    assert all(d.torque_command() == 0.0 for d in robot.drives)
    wait_for(lambda: all(t == 0.0 for t in robot.truth()["tau_nm"]), 1.0)
    # Recovery needs Clear_Errors and a new closed-loop request.
    arm(host.axes)
    feed(host.axes, (1.0, 1.0), 0.05)
    assert all(d.torque_command() > 0 for d in robot.drives)


def _slip(rig, floor: str, torque: float = 4.0, duration: float = 0.6) -> tuple[float, float]:
    """Median wheel slip over the second half of a torque step, and the final speed.

    (The first milliseconds slip on any floor: the wheels spin up before the
    tyre force builds up.)
    """
    robot, host = rig(floor=floor)
    arm(host.axes)
    samples = []

    def sample() -> None:
        t = robot.truth()
        samples.append((t["t_s"], float(max(abs(t["slip"])))))

    feed(host.axes, (torque, torque), duration, each=sample)
    t_mid = (samples[0][0] + samples[-1][0]) / 2
    return statistics.median(s for t, s in samples if t >= t_mid), robot.truth()["v_mps"]


def test_ice_slips_more_than_dry(rig):
    dry_slip, dry_v = _slip(rig, "floor-a")
    ice_slip, ice_v = _slip(rig, "floor-c")
    print(f"4 N m per wheel for 0.6 s: slip (second half) dry {dry_slip:.3f} (v {dry_v:.2f} m/s), "
          f"ice {ice_slip:.3f} (v {ice_v:.2f} m/s)")
    assert ice_slip > 0.5 and dry_slip < 0.2 and ice_slip > 5 * dry_slip
    assert ice_v < dry_v


@pytest.mark.parametrize("rate_hz", [20.0, 50.0])
def test_position_fixes_rate_and_noise(ls_host, rate_hz):
    """Lockstep: one fix every rate_hz-th of a second of robot time, stamped
    with the instant it samples, delivered in the step that takes it."""
    fixes: list[tuple[float, float, float, float]] = []  # t, x error, y error, received
    holder: list = []

    def on_fix(t: float, x: float, y: float) -> None:
        truth = holder[0].robot.truth()
        fixes.append((t, x - truth["x_m"], y - truth["y_m"], holder[0].clock()))

    h = ls_host(floor="floor-a", position_rate_hz=rate_hz, position_noise_m=0.005,
                on_position_fix=on_fix, seed=3)
    holder.append(h)
    h.run_for(2.0)
    stamps = [f[0] for f in fixes]
    spacing = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
    noise = statistics.pstdev([f[1] for f in fixes] + [f[2] for f in fixes])
    print(f"position fixes at {rate_hz:g} Hz: {len(fixes)} in 2 s, noise {noise * 1e3:.2f} mm")
    assert len(fixes) == int(2.0 * rate_hz)
    assert all(d == pytest.approx(1.0 / rate_hz, abs=1e-9) for d in spacing)
    assert all(f[3] == f[0] for f in fixes)  # delivered at the instant it samples
    assert 0.0035 < noise < 0.0075  # 0.005 m configured
    assert h.robot.stats()["position_fixes"] == len(fixes)
    assert h.robot.last_position_fix()[0] == fixes[-1][0]


def test_fault_silence_drop_and_bad_frames(ls_host):
    h = ls_host(floor="floor-a", heartbeat_period_s=0.02)
    left, right = h.axes
    h.run_for(0.05)
    assert left.age("encoder") <= 0.001 and right.age("encoder") <= 0.001

    h.robot.silence_drive(0)
    h.run_for(0.3)
    assert left.age("heartbeat") > 0.28 and left.age("encoder") == pytest.approx(0.3, abs=1e-6)
    assert right.age("heartbeat") < 0.021 and right.age("encoder") <= 0.001
    h.robot.silence_drive(0, on=False)
    h.step()
    assert left.age("encoder") == 0.0

    h.robot.drop_frames(1, 0.5)
    n_l, n_r = left.raw_snapshot().frames_received, right.raw_snapshot().frames_received
    dropped0 = h.robot.drives[1].state().tx_dropped
    h.run_for(0.5)
    got_l = left.raw_snapshot().frames_received - n_l
    got_r = right.raw_snapshot().frames_received - n_r
    print(f"drop 0.5 on node 1: received {got_r} vs {got_l} from node 0 "
          f"(ratio {got_r / got_l:.2f})")
    assert 0.4 < got_r / got_l < 0.6
    assert h.robot.drives[1].state().tx_dropped - dropped0 == got_l - got_r
    h.robot.drop_frames(1, 0.0)

    from hil.odrive import BAD_FRAME_KINDS

    for kind in BAD_FRAME_KINDS:
        before = right.raw_snapshot()
        h.robot.inject_bad_frame(1, kind)
        h.poller.poll()
        after = right.raw_snapshot()
        if kind == "unknown_cmd":
            assert after.unknown_frames == before.unknown_frames + 1
        elif kind == "bad_enum":  # well-formed (axis state 99): delivered, not malformed
            assert after.frames_received == before.frames_received + 1
        else:
            assert after.malformed_frames == before.malformed_frames + 1
    assert right.raw_snapshot().malformed_frames == len(BAD_FRAME_KINDS) - 2
    assert left.raw_snapshot().malformed_frames == 0


def test_fault_delay_frames():
    """RTR round trip with the drive's cyclic encoder message off."""
    from hil import VirtualRobot

    channel = f"vr-{uuid.uuid4().hex}"
    with VirtualRobot(floor="floor-a", can_channel=channel, encoder_period_s=0.0) as robot:
        host = Host("virtual", channel)
        try:
            axis = host.axes[0]

            def round_trip() -> float:
                t = time.monotonic()
                axis.request_encoder_estimates()
                assert axis.wait_for("encoder", 2.0, newer_than=t)
                return axis.raw_snapshot().received_at["encoder"] - t

            base = min(round_trip() for _ in range(5))
            robot.delay_frames(0, 0.05)
            delayed = min(round_trip() for _ in range(5))
            robot.delay_frames(0, 0.0)
            print(f"RTR round trip {base * 1e3:.2f} ms, with 50 ms delay {delayed * 1e3:.2f} ms")
            assert base < 0.03
            assert 0.05 <= delayed < 0.05 + 0.1
        finally:
            host.close()


def test_fault_forced_error(rig):
    from firmware_io.drivers import DriveStatus
    from firmware_io.odrive.codec import ODriveError

    robot, host = rig(floor="floor-a", heartbeat_period_s=0.02)
    arm(host.axes)
    feed(host.axes, (1.0, 1.0), 0.05)
    err = robot.force_drive_error(1, "DRV_FAULT")
    assert err == ODriveError.DRV_FAULT
    wait_for(lambda: host.axes[1].snapshot().status is DriveStatus.FAULT, 1.0)
    s = host.axes[1].snapshot()
    assert "DRV_FAULT" in s.error_names
    assert robot.drives[1].torque_command() == 0.0
    feed(host.axes, (1.0, 1.0), 0.05)
    assert robot.drives[0].torque_command() > 0 and robot.drives[1].torque_command() == 0
    arm(host.axes)  # Clear_Errors + closed loop
    assert host.axes[1].snapshot().errors == 0


def test_fault_imu_unplug_replug_and_garbage(rig, imu_client):
    robot, host = rig(floor="floor-a")
    imu = imu_client(robot.imu_path)
    wait_for(lambda: imu.snapshot().packets > 10)
    dropped = imu.snapshot().dropped_bytes
    robot.inject_imu_garbage(100)
    wait_for(lambda: imu.snapshot().dropped_bytes >= dropped + 100, 1.0)
    n = imu.snapshot().packets
    wait_for(lambda: imu.snapshot().packets > n + 10, 1.0)  # still parsing after garbage

    old_pty = robot.imu.path
    robot.unplug_imu()
    wait_for(lambda: imu.snapshot().disconnects == 1, 2.0)
    assert not os.path.lexists(robot.imu_path)
    new_pty = robot.replug_imu()
    assert os.path.realpath(robot.imu_path) == new_pty
    wait_for(lambda: imu.snapshot().reconnects == 1 and imu.snapshot().connected, 3.0)
    t = time.monotonic()
    wait_for(lambda: (imu.snapshot().received_at["angle"] or 0) > t, 1.0)
    print(f"IMU replugged {old_pty} -> {new_pty}")


# --------------------------------------------------------------------------
# cross-process, in a private network namespace


def test_cross_process_udp_multicast_in_netns(tmp_path):
    ok, reason = unshare_available()
    if not ok:
        pytest.skip(f"cross-process udp_multicast test needs a private network namespace: {reason}")
    env = dict(os.environ, **{INNER_ENV: "1"})
    proc = run_isolated(
        [sys.executable, "-P", "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider",
         f"{Path(__file__).resolve()}::test_inner_cross_process", f"--basetemp={tmp_path}/inner"],
        90, cwd=ROOT, env=env)
    out = proc.stdout + proc.stderr
    print(out[-3000:])
    assert proc.returncode == 0, out[-4000:]
    assert "1 passed" in out, out[-4000:]


class _Lines:
    """stdout lines of a subprocess through a queue (reads never block the test)."""

    def __init__(self, stream) -> None:
        self.q: queue.Queue[str] = queue.Queue()
        self.all: list[str] = []
        threading.Thread(target=self._pump, args=(stream,), daemon=True).start()

    def _pump(self, stream) -> None:
        for line in stream:
            self.q.put(line.rstrip("\n"))
        self.q.put("<EOF>")

    def next(self, timeout: float = 10.0) -> str:
        try:
            line = self.q.get(timeout=timeout)
        except queue.Empty:
            pytest.fail(f"no output from the virtual robot within {timeout} s; got {self.all}")
        self.all.append(line)
        return line

    def until(self, prefix: str, timeout: float = 10.0) -> str:
        deadline = time.monotonic() + timeout
        while True:
            line = self.next(max(0.01, deadline - time.monotonic()))
            if line.startswith(prefix):
                return line
            if line == "<EOF>":
                pytest.fail(f"virtual robot exited before {prefix!r}: {self.all}")


def test_inner_cross_process(tmp_path):
    if os.environ.get(INNER_ENV) != "1":
        pytest.skip("runs inside the netns of test_cross_process_udp_multicast_in_netns")
    # Never send multicast on real interfaces.
    assert loopback_only(), "not in a loopback-only network namespace"
    import msgpack

    from firmware_io.drivers import DriveStatus
    from firmware_io.imu.client import WitImuClient
    from firmware_io.odrive.codec import AxisState, ODriveError

    fix_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fix_sock.bind(("127.0.0.1", 0))
    fix_sock.settimeout(0.05)
    port = fix_sock.getsockname()[1]
    group = "239.74.163.2"
    robot = subprocess.Popen(
        [sys.executable, "-P", "-m", "slipd.cli", "virtual-robot", "--floor", "floor-a",
         "--can-interface", "udp_multicast", "--can-channel", group, "--seed", "1",
         "--heartbeat-period-s", "0.02", "--imu-link", str(tmp_path / "imu0"),
         "--position-fix-udp", f"127.0.0.1:{port}"],
        cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, bufsize=1,
    )
    lines = _Lines(robot.stdout)
    host = imu = None

    def command(text: str) -> str:
        robot.stdin.write(text + "\n")
        robot.stdin.flush()
        while True:
            line = lines.next(5.0)
            if line.startswith(("ok", "error")):
                return line

    try:
        imu_path = lines.until("imu: ", 30.0).split(": ", 1)[1]
        assert imu_path == str(tmp_path / "imu0")
        assert lines.until("can: ").startswith(f"can: udp_multicast {group}")
        lines.until("ready")
        host = Host("udp_multicast", group)
        imu = WitImuClient(imu_path, 921600).open()
        for axis in host.axes:
            assert axis.wait_for("heartbeat", 10.0)
        arm(host.axes, 5.0)
        feed(host.axes, (3.0, 3.0), 0.6)
        s = [a.snapshot() for a in host.axes]
        truth = json.loads(command("truth").split(" ", 2)[2])
        print(f"cross-process: rim speeds {s[0].rim_speed_m_s:.3f}/{s[1].rim_speed_m_s:.3f} m/s,"
              f" truth v {truth['v_mps']:.3f} m/s, x {truth['x_m']:.3f} m")
        assert truth["x_m"] > 0.1 and abs(truth["y_m"]) < 0.02
        for st in s:
            assert st.status is DriveStatus.ARMED
            assert st.rim_speed_m_s == pytest.approx(truth["v_mps"], abs=0.1)
        assert imu.snapshot().age("angle") < 0.1
        assert abs(wrap(imu.snapshot().yaw_rad - truth["theta_rad"])) < 0.05

        # the host goes quiet: both axes idle on their watchdogs
        for axis in host.axes:
            t_last = axis.raw_snapshot().last_input_at
            t_hb, hb = first_heartbeat(
                axis, lambda h: h.axis_state == AxisState.IDLE, t_last, 2.0
            )
            assert hb.axis_error & ODriveError.WATCHDOG_TIMER_EXPIRED
            print(f"cross-process: node {axis.node_id} IDLE (watchdog) seen "
                  f"{(t_hb - t_last) * 1e3:.1f} ms after its last torque command")
            assert t_hb - t_last < 0.1 + 0.02 + 0.2

        # position fixes over UDP (drain what queued, then count for 1 s)
        def recv_fix():
            try:
                return msgpack.unpackb(fix_sock.recv(4096), raw=False)
            except (TimeoutError, BlockingIOError):
                return None

        # Non-blocking: what is queued now, not "until a gap": with a 50 ms
        # timeout against 20 Hz fixes that loop ran until the jitter left a
        # gap (42 s of this test's 45 s idle; past the 90 s limit under load).
        fix_sock.setblocking(False)
        while recv_fix() is not None:
            pass
        fix_sock.settimeout(0.05)
        got = []
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            fix = recv_fix()
            if fix is not None:
                got.append(fix)
        print(f"cross-process: {len(got)} position fixes in 1 s over UDP")
        assert len(got) == pytest.approx(20, rel=0.2)
        assert set(got[0]) == {"t_monotonic_s", "x_m", "y_m", "seq"}
        assert all(b["seq"] == a["seq"] + 1 for a, b in zip(got, got[1:], strict=False))
        assert abs(got[-1]["t_monotonic_s"] - time.monotonic()) < 0.5

        # fault injection from stdin
        assert command("silence 0") == "ok silence 0"
        time.sleep(0.3)
        assert host.axes[0].age("heartbeat") > 0.2 and host.axes[1].age("heartbeat") < 0.1
        assert command("unsilence 0") == "ok unsilence 0"
        wait_for(lambda: host.axes[0].age("heartbeat") < 0.1, 2.0)
        assert command("error 1 DRV_FAULT") == "ok error 1 DRV_FAULT"
        wait_for(lambda: "DRV_FAULT" in host.axes[1].snapshot().error_names, 2.0)
        assert command("drop 2 0.5").startswith("error:")
        assert command("frobnicate").startswith("error:")
        assert command("garbage 100") == "ok garbage 100"
        assert command("unplug-imu") == "ok unplug-imu"
        wait_for(lambda: imu.snapshot().disconnects == 1, 3.0)
        assert command("replug-imu").startswith("ok replug-imu /dev/pts/")
        wait_for(lambda: imu.snapshot().connected and imu.snapshot().age("angle") < 0.1, 3.0)

        stats = json.loads(command("stats").split(" ", 2)[2])
        assert stats["steps"] > 500 and stats["error"] == ""

        robot.send_signal(signal.SIGTERM)
        assert robot.wait(10.0) == 0
        while lines.next(5.0) != "<EOF>":
            pass
        assert any(line.startswith("stopped steps") for line in lines.all), lines.all
    finally:
        if imu is not None:
            imu.close()
        if host is not None:
            host.close()
        if robot.poll() is None:
            robot.kill()
            robot.wait(5.0)
        fix_sock.close()


# --------------------------------------------------------------------------
# CLI pieces (in-process)


def test_cli_command_parser_and_refusals(rig, capsys):
    from slipd.cli import main
    from slipd.commands.virtual_robot import handle_command

    args = ["virtual-robot", "--can-interface", "virtual", "--can-channel", "x"]
    assert main(args + ["--position-fix-udp", "192.168.1.2:9000"]) == 2
    assert "non-loopback" in capsys.readouterr().err
    if not loopback_only():
        assert main(["virtual-robot", "--can-interface", "udp_multicast",
                     "--can-channel", "239.74.163.2"]) == 2
        assert "unshare -n" in capsys.readouterr().err

    robot, host = rig(floor="floor-a")
    assert handle_command(robot, "silence 1") == "ok silence 1"
    assert handle_command(robot, "unsilence 1") == "ok unsilence 1"
    assert handle_command(robot, "drop 0 0.25") == "ok drop 0 0.25"
    assert handle_command(robot, "drop 0 1.5").startswith("error:")
    assert handle_command(robot, "delay 1 0.01") == "ok delay 1 0.01"
    assert handle_command(robot, "badframe 0 nan") == "ok badframe 0 nan"
    assert handle_command(robot, "error 0 DRV_FAULT") == "ok error 0 DRV_FAULT"
    assert robot.drives[0].state().active_errors.name == "DRV_FAULT"
    assert handle_command(robot, "error 0 NOPE").startswith("error: unknown ODrive error")
    assert handle_command(robot, "transient 1 DC_BUS_UNDER_VOLTAGE") == \
        "ok transient 1 DC_BUS_UNDER_VOLTAGE"
    st = robot.drives[1].state()
    assert st.active_errors == 0 and st.disarm_reason.name == "DC_BUS_UNDER_VOLTAGE"
    assert handle_command(robot, "transient 1").startswith("error: usage")
    assert handle_command(robot, "garbage 10") == "ok garbage 10"
    assert handle_command(robot, "reset 1 0 0") == "ok reset 1 0 0"
    truth = json.loads(handle_command(robot, "truth").split(" ", 2)[2])
    assert truth["x_m"] == pytest.approx(1.0, abs=1e-3)
    for line in ("", "   "):
        assert handle_command(robot, line) == ""
    for line in ("silence", "silence 2", "drop x 1", "garbage lots", "frobnicate", "reset 1"):
        assert handle_command(robot, line).startswith("error:"), line
    # misconfigure a drive for `slipd drives`, heat it, sag its bus
    assert handle_command(robot, "param 0 axis0.config.enable_watchdog") == \
        "ok param 0 axis0.config.enable_watchdog True"
    assert handle_command(robot, "param 0 axis0.config.enable_watchdog false") == \
        "ok param 0 axis0.config.enable_watchdog False"
    assert handle_command(robot, "param 1 axis0.controller.config.control_mode 2") == \
        "ok param 1 axis0.controller.config.control_mode 2"
    assert handle_command(robot, "param 1 axis0.config.motor.torque_constant 0.05") == \
        "ok param 1 axis0.config.motor.torque_constant 0.05"
    assert handle_command(robot, "save 0") == "ok save 0"
    assert robot.drives[0].state().saves == 1
    assert handle_command(robot, "hot 1 90 70") == "ok hot 1 90 70"
    assert robot.drives[1].state().fet_temperature_c == 90.0
    assert handle_command(robot, "vbus 0 21.5") == "ok vbus 0 21.5"
    assert robot.drives[0].state().bus_voltage_v == 21.5
    for line in ("param 0 axis0.nonsense 1", "param 0 axis0.config.enable_watchdog maybe",
                 "param 0 axis0.controller.config.control_mode 1.5", "param 0 vbus_voltage 3",
                 "hot 0 90", "vbus 2 20"):
        answer = handle_command(robot, line)
        assert answer.startswith("error:") and "\n" not in answer, (line, answer)
    stop = threading.Event()
    assert handle_command(robot, "quit", stop) == "ok quit" and stop.is_set()




def test_cia402_error_command_and_the_stdin_reader_survive(rig, monkeypatch):
    """`error 0 0x2310` on CiA 402 drives faults node 0 and answers; the
    commands after it are still read (the reader once died on the answer)."""
    import io

    from firmware_io.cia402.codec import DriveState
    from slipd.commands import virtual_robot as vr

    robot, _host = rig(drives="cia402")
    assert vr.handle_command(robot, "error 0 0x2310") == "ok error 0 0x2310"
    st = robot.drives[0].state()
    assert st.drive_state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE)
    assert "0x2310" in st.fault_reason
    for line in ("error 0 DRV_FAULT", "error 0 0", "error 0 0x10000"):
        answer = vr.handle_command(robot, line)
        assert answer.startswith("error:") and "EMCY code" in answer, (line, answer)

    # the stdin reader: one command raising anything does not end it
    r, w = os.pipe()
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.FileIO(r, "rb")))
    answers: list[str] = []
    stop = threading.Event()
    boom = {"n": 0}
    real = vr.handle_command

    def flaky(robot_, line, stop_=None):
        if line.startswith("boom"):
            boom["n"] += 1
            raise AttributeError("'int' object has no attribute 'name'")
        return real(robot_, line, stop_)

    monkeypatch.setattr(vr, "handle_command", flaky)
    t = threading.Thread(target=vr._serve_stdin, args=(stop, answers.append, robot), daemon=True)
    t.start()
    try:
        os.write(w, b"error 1 0x2310\nboom\nvbus 1 20\nsilence 0\nunsilence 0\n")
        deadline = time.monotonic() + 10.0
        while len(answers) < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert answers[0] == "ok error 1 0x2310"
        assert answers[1].startswith("error: AttributeError") and boom["n"] == 1
        assert answers[2:] == ["ok vbus 1 20", "ok silence 0", "ok unsilence 0"]
        assert robot.drives[1].state().drive_state in (DriveState.FAULT,
                                                       DriveState.FAULT_REACTION_ACTIVE)
    finally:
        stop.set()
        os.close(w)
        t.join(2.0)
