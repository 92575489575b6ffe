"""A virtual differential-drive robot: two ODrives (or CiA 402 drives) on CAN,
a WIT IMU on a pty, an absolute position sensor, and the traction plant from
slipd's core.

``drives="cia402"`` puts virtual CiA 402 nodes
(:mod:`hil.cia402`) on the bus instead of the ODrives: by
default nodes 1 and 2 with one axis each, ``cia402_nodes=((1, 0), (1, 1))``
one dual-channel node; the same plant, sensors and scenarios.
``cia402_velocity_unit`` ("rpm", "0.001rpm", ...) makes the nodes report
velocity 0x606C in that unit (their SI unit velocity 0x60A9), as an EPOS4
does; the default is encoder increments/s.

``VirtualRobot`` is the hardware a slipd supervisor talks to in
hardware-in-the-loop runs. It couples

* two :class:`~hil.odrive.VirtualODrive` axes (left node 0,
  right node 1), each on its own python-can bus object opened from
  ``(can_interface, can_channel)`` as each real drive has its own
  transceiver; both mounted with direction +1 (positive motor torque drives
  the wheel forward);
* a :class:`~hil.imu.VirtualWitImu` on a pty published at a
  stable symlink (:attr:`VirtualRobot.imu_path`);
* slipd's ``TractionPlant`` (``slipd.scenarios.traction_plant_params``) and
  ``SensorModel``, stepped in real time by one physics thread.

Physics step (default 1 kHz, absolute deadlines from ``slipd.RateTimer``):

1. wheel torque [N m] = drive ``torque_command()`` (motor side, 0 unless the
   axis is in closed loop) x ``gear_ratio``;
2. ``plant.step(tau, dt)`` (releases the GIL);
3. ``SensorModel.measure``: quantised wheel angles (``encoder_counts_per_rev``
   per wheel revolution), speed from angle differences, IMU yaw / yaw rate
   with the configured noise and bias, position fix with
   ``position_noise_m`` every ``rate_hz / position_rate_hz`` steps;
4. motor-side feedback ``set_feedback(angle / 2 pi * gear_ratio, speed / 2 pi
   * gear_ratio)`` to each drive (sent on CAN at ``encoder_period_s``);
   the IMU sends the latest yaw / yaw rate at ``imu_rate_hz``;
5. each new position fix goes to ``on_position_fix(t_monotonic_s, x_m,
   y_m)`` from a separate delivery thread (a slow callback never stalls the
   physics). ``t_monotonic_s`` is the ``time.monotonic()`` instant the fix
   samples (the step's nominal deadline; CLOCK_MONOTONIC, valid across
   processes on one machine).

Real time: when the thread wakes late (GIL contention, a loaded machine) it
catches up by stepping the plant once per missed period, at most
``max_catchup_steps`` at a time, so plant time follows the wall clock;
periods beyond that are dropped and counted as ``lost_steps``.

Drive watchdogs are enabled (``watchdog_timeout_s``; 0 disables): a host that
stops sending ``Set_Input_Torque`` sees both axes fall to IDLE with
WATCHDOG_TIMER_EXPIRED, and the plant gets zero torque.

Drive defaults differ from a bare ``VirtualODrive`` where the robot needs it:
the torque-mode velocity limiter stays on but with ``velocity_limit_rev_s =
100`` motor rev/s (2 m/s rim speed at 20:1, r = 0.0625 m), and
``current_limit_a = 40`` A with 0.04 N m/A (1.6 N m motor, 32 N m wheel, above
the ~20 N m a dry floor can transmit). A host can change both with Set_Limits.

This module imports slipd's compiled core only when a robot is constructed,
so ``hil`` stays importable without it.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import can
import numpy as np

from firmware_io.bus import open_bus
from firmware_io.clock import Clock
from firmware_io.netns import check_multicast_isolation
from firmware_io.odrive.codec import ControlMode, ODriveError
from firmware_io.poller import BusPoller
from hil.imu import VirtualWitImu
from hil.odrive import VirtualODrive

if TYPE_CHECKING:  # the compiled core is imported lazily (see the module docstring)
    from slipd import Floor, SensorParams, TractionPlantParams

log = logging.getLogger("hil.robot")

PositionFixCallback = Callable[[float, float, float], None]

NODE_IDS: tuple[int, int] = (0, 1)
DRIVE_PROTOCOLS = ("odrive", "cia402")
# CiA 402 wheels: (node id, axis); two single-axis nodes by default
CIA402_NODES: tuple[tuple[int, int], tuple[int, int]] = ((1, 0), (2, 0))
DEFAULT_GEAR_RATIO = 20.0  # motor revolutions per wheel revolution
DEFAULT_WHEEL_RADIUS_M = 0.0625
_TWO_PI = 2.0 * math.pi
_STANDARD_GRAVITY = 9.80665
_ACCEL_CLAMP_M_S2 = 15.0 * _STANDARD_GRAVITY  # inside the WIT +-16 g range
_RATE_CLAMP_RAD_S = math.radians(1990.0)  # inside the WIT +-2000 deg/s range


def _copy_sensor_params(src: SensorParams) -> SensorParams:
    from slipd import SensorParams

    dst = SensorParams()
    for name in (
        "encoder_counts_per_rev",
        "speed_filter_tau_s",
        "imu_yaw_noise_rad",
        "imu_yaw_bias_rad",
        "imu_rate_noise_radps",
        "imu_rate_bias_radps",
        "position_noise_m",
        "position_period_steps",
        "delay_steps",
        "seed",
    ):
        setattr(dst, name, getattr(src, name))
    return dst


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return value


class VirtualRobot:
    """Virtual two-wheel robot on CAN + pty. See the module docstring.

    Parameters (SI units):
        floor: a floor name (``floor-a`` dry, ``floor-b`` wet, ``floor-c`` ice,
            ``ice-patch`` dry with ice at x in [2, 3] m) or a ``slipd.Floor``.
        can_interface, can_channel: python-can interface and channel; each
            drive opens its own bus object. ``udp_multicast`` is refused
            outside a loopback-only network namespace.
        rate_hz: physics step rate [Hz].
        imu_rate_hz: WIT packet burst rate [Hz].
        position_rate_hz: absolute position fix rate [Hz] (<= rate_hz; the fix
            period is rounded to whole physics steps).
        position_noise_m: position fix noise per axis, standard deviation [m].
        on_position_fix: ``callback(t_monotonic_s, x_m, y_m)`` or None.
        seed: seeds the sensor noise and the drives' frame-drop RNG.
        watchdog_timeout_s: drive watchdog timeout [s]; 0 disables it.
        heartbeat_period_s, encoder_period_s: drive cyclic message periods [s].

    Keyword-only extras: ``gear_ratio`` (motor rev per wheel rev),
    ``wheel_radius_m`` (sets the plant's radius), ``sensor_params`` (a
    ``slipd.SensorParams`` template; its position noise/period and seed are
    replaced by the arguments above), ``plant_params`` (a
    ``slipd.TractionPlantParams``; ``floor`` then replaces its floor),
    drive limits, ``imu_link_path``, ``bus_kwargs`` (extra python-can
    options), ``max_catchup_steps``.
    """

    def __init__(
        self,
        floor: str | Floor = "ice-patch",
        can_interface: str = "virtual",
        can_channel: str = "vr0",
        rate_hz: float = 1000.0,
        imu_rate_hz: float = 200.0,
        position_rate_hz: float = 20.0,
        position_noise_m: float = 0.005,
        on_position_fix: PositionFixCallback | None = None,
        seed: int = 0,
        watchdog_timeout_s: float = 0.1,
        heartbeat_period_s: float = 0.1,
        encoder_period_s: float = 0.001,
        *,
        gear_ratio: float = DEFAULT_GEAR_RATIO,
        wheel_radius_m: float | None = None,
        sensor_params: SensorParams | None = None,
        plant_params: TractionPlantParams | None = None,
        velocity_limit_rev_s: float = 100.0,
        current_limit_a: float = 40.0,
        torque_constant_nm_a: float = 0.04,
        control_mode: ControlMode = ControlMode.TORQUE,
        imu_link_path: str | None = None,
        bus_kwargs: Mapping[str, Any] | None = None,
        max_catchup_steps: int = 50,
        clock: Clock = time.monotonic,
        lockstep: bool = False,
        drives: str = "odrive",
        cia402_nodes: tuple[tuple[int, int], tuple[int, int]] | None = None,
        cia402_modes: int | None = None,
        cia402_velocity_unit: str | int = "increments_per_s",
    ) -> None:
        from slipd import RateTimer, SensorModel, TractionPlant
        from slipd.scenarios import (
            floor_by_name,
            traction_plant_params,
            virtual_robot_sensor_params,
        )

        self.rate_hz = _positive("rate_hz", rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.imu_rate_hz = _positive("imu_rate_hz", imu_rate_hz)
        self.position_rate_hz = _positive("position_rate_hz", position_rate_hz)
        if self.position_rate_hz > self.rate_hz:
            raise ValueError(
                f"position_rate_hz ({position_rate_hz}) must not exceed rate_hz ({rate_hz})"
            )
        if not (math.isfinite(position_noise_m) and position_noise_m >= 0):
            raise ValueError(f"position_noise_m must be >= 0, got {position_noise_m!r}")
        if not (math.isfinite(watchdog_timeout_s) and watchdog_timeout_s >= 0):
            raise ValueError(f"watchdog_timeout_s must be >= 0, got {watchdog_timeout_s!r}")
        if int(max_catchup_steps) < 1:
            raise ValueError(f"max_catchup_steps must be >= 1, got {max_catchup_steps!r}")
        self.gear_ratio = _positive("gear_ratio", gear_ratio)
        if drives not in DRIVE_PROTOCOLS:
            raise ValueError(f"drives must be one of {', '.join(DRIVE_PROTOCOLS)}, got {drives!r}")
        self.protocol = drives
        # CiA 402: (node id, axis) per wheel; two nodes of one axis each by
        # default, ((1, 0), (1, 1)) for one dual-channel node.
        self.cia402_nodes = tuple(cia402_nodes or CIA402_NODES)
        self.node_ids: tuple[int, int] = NODE_IDS if drives == "odrive" else (
            self.cia402_nodes[0][0], self.cia402_nodes[1][0])
        self.directions: tuple[int, int] = (1, 1)
        self.can_interface = can_interface
        self.can_channel = can_channel
        self.position_noise_m = float(position_noise_m)
        self.seed = int(seed)
        self.watchdog_timeout_s = float(watchdog_timeout_s)
        self.max_catchup_steps = int(max_catchup_steps)
        self.on_position_fix = on_position_fix
        self._clock = clock
        self.lockstep = bool(lockstep)
        self._poller: BusPoller | None = None

        # -- plant and sensors ----------------------------------------------
        self.floor_name = floor if isinstance(floor, str) else "custom"
        floor_obj = floor_by_name(floor) if isinstance(floor, str) else floor
        if plant_params is None:
            params = traction_plant_params(floor_obj)
        else:
            params = plant_params
            params.floor = floor_obj
        if wheel_radius_m is not None:
            robot = params.robot
            robot.wheel_radius_m = _positive("wheel_radius_m", wheel_radius_m)
            params.robot = robot
        self.wheel_radius_m = float(params.robot.wheel_radius_m)
        self.track_m = float(params.robot.track_m)
        self.plant_params = params
        self._plant = TractionPlant(params)
        sp = _copy_sensor_params(sensor_params or virtual_robot_sensor_params())
        self.position_period_steps = max(1, round(self.rate_hz / self.position_rate_hz))
        sp.position_noise_m = self.position_noise_m
        sp.position_period_steps = self.position_period_steps
        sp.seed = self.seed
        self.sensor_params = sp
        self._sensors = SensorModel(sp)
        self._sensors.reset(self._plant.state)
        self._timer = RateTimer(self.dt_s)

        # -- shared state (guarded by _lock) --------------------------------
        self._lock = threading.Lock()
        self._meas_count = 0
        self._tau = np.zeros(2)
        self._imu_yaw = 0.0
        self._imu_rate = 0.0
        self._imu_prev: tuple[float, float] | None = None  # (t_s, v_mps) at last IMU sample
        self._steps = 0
        self._catchup = 0
        self._lost = 0
        self._fixes = 0
        self._last_fix: tuple[float, float, float] | None = None
        self._error: str = ""

        # -- devices ----------------------------------------------------------
        check_multicast_isolation(can_interface)
        kwargs = dict(bus_kwargs or {})
        self._buses: list[can.BusABC] = []
        self._cia_notifier: can.Notifier | None = None
        try:
            # One bus object (one socket, one Notifier thread) for both drives:
            # with a bus object each, every frame the daemon sends is copied
            # to, and wakes, two receive threads here, a cost of the emulation
            # (on udp_multicast it lands in the daemon's sendto) that a real
            # CAN bus does not have.
            bus = open_bus(can_interface, can_channel, **kwargs)
            self._buses.append(bus)
            # Lockstep: no Notifier thread; step() drains the bus itself.
            if drives == "cia402":
                self._open_cia402(bus, cia402_modes, clock, cia402_velocity_unit)
            else:
                odrives: list[Any] = []
                self._open_odrives(bus, odrives, heartbeat_period_s, encoder_period_s,
                                   torque_constant_nm_a, control_mode, current_limit_a,
                                   velocity_limit_rev_s, clock)
                self._drives = (odrives[0], odrives[1])
                self._tick_targets = list(self._drives)
            self._imu = VirtualWitImu(
                self.imu_rate_hz, link_path=imu_link_path, source=self._imu_sample,
                seed=self.seed, clock=clock,
            )
        except BaseException:
            self._close_buses()
            raise

        # -- threads -----------------------------------------------------------
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._fix_cond = threading.Condition(threading.Lock())
        self._fix_queue: collections.deque[tuple[float, float, float]] = collections.deque(
            maxlen=1024
        )
        self._fix_thread: threading.Thread | None = None
        self._started = False
        self._stopped = False
        self._publish_feedback_locked()


    def _open_odrives(self, bus: can.BusABC, out: list[Any], heartbeat_period_s: float,
                      encoder_period_s: float, torque_constant_nm_a: float,
                      control_mode: ControlMode, current_limit_a: float,
                      velocity_limit_rev_s: float, clock: Clock) -> None:
        notifier = BusPoller(bus) if self.lockstep else None
        self._poller = notifier
        for i, node in enumerate(self.node_ids):
            out.append(
                VirtualODrive(
                    bus,
                    node,
                    heartbeat_period_s=heartbeat_period_s,
                    encoder_period_s=encoder_period_s,
                    watchdog_enabled=self.watchdog_timeout_s > 0,
                    watchdog_timeout_s=self.watchdog_timeout_s,
                    torque_constant_nm_a=torque_constant_nm_a,
                    # A set-up robot's drives boot in torque control (saved
                    # with slipd drives --apply); POSITION is the firmware's
                    # out-of-the-box default, for tests of that check.
                    control_mode=control_mode,
                    current_limit_a=current_limit_a,
                    velocity_limit_rev_s=velocity_limit_rev_s,
                    seed=self.seed * 2 + i,
                    notifier=notifier,
                    clock=clock,
                )
            )

    def _open_cia402(self, bus: can.BusABC, modes: int | None, clock: Clock,
                     velocity_unit: str | int) -> None:
        # One canopen Network for the robot's nodes (one bus object, as for
        # the ODrives); lockstep: step() drains the bus into it.
        import canopen

        from hil.cia402 import VirtualCia402Axis, VirtualCia402Node

        net = canopen.Network(bus)
        self._cia_network = net
        self._poller = BusPoller(bus, [net.listeners[0]]) if self.lockstep else None
        per_node: dict[int, int] = {}
        for node_id, axis in self.cia402_nodes:
            per_node[node_id] = max(per_node.get(node_id, 0), axis + 1)
        nodes = {nid: VirtualCia402Node(bus, nid, axes=n, clock=clock, network=net,
                                        supported_modes=modes, velocity_unit=velocity_unit)
                 for nid, n in per_node.items()}
        self.cia402 = nodes
        left, right = (VirtualCia402Axis(nodes[n], a) for n, a in self.cia402_nodes)
        self._drives = (left, right)  # type: ignore[assignment]
        self._tick_targets = list(nodes.values())

    # -- properties --------------------------------------------------------
    @property
    def drives(self) -> tuple[VirtualODrive, VirtualODrive]:
        """(left node 0, right node 1)."""
        return self._drives

    @property
    def imu(self) -> VirtualWitImu:
        return self._imu

    @property
    def imu_path(self) -> str:
        """Stable symlink to the IMU's pty (open it with pyserial; it survives replug)."""
        return self._imu.link_path

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- lifecycle ---------------------------------------------------------
    def start(self) -> VirtualRobot:
        """Start the drives, the IMU, the position-fix delivery and the physics thread."""
        if self._started:
            if self._stopped:
                raise RuntimeError("a stopped VirtualRobot cannot be restarted; make a new one")
            return self
        self._started = True
        if self.lockstep:
            for target in self._tick_targets:
                target.start(threaded=False)
            return self
        if self.protocol == "cia402":
            # one Notifier for the nodes' shared Network; each node ticks itself
            self._cia_notifier = can.Notifier(self._buses[0], self._cia_network.listeners, 0.1)
            for target in self._tick_targets:
                target.start(threaded=True, deliver=False)
        else:
            for drive in self._drives:
                drive.start()
        self._imu.start()
        self._stop.clear()
        self._fix_thread = threading.Thread(
            target=self._deliver_fixes, name="virtual-robot-fixes", daemon=True
        )
        self._fix_thread.start()
        self._thread = threading.Thread(
            target=self._run, name="virtual-robot-physics", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop all threads, close the buses, remove the IMU pty and link. Idempotent."""
        if self._stopped:
            return
        self._stopped = True
        self._stop.set()
        with self._fix_cond:
            self._fix_cond.notify_all()
        for t in (self._thread, self._fix_thread):
            if t is not None:
                t.join(timeout=2.0)
        self._thread = self._fix_thread = None
        for target in self._tick_targets:
            target.stop()
        if self._cia_notifier is not None:
            self._cia_notifier.stop(1.0)
            self._cia_notifier = None
        self._imu.stop()
        self._close_buses()

    def close(self) -> None:
        """Alias of :meth:`stop`."""
        self.stop()

    def _close_buses(self) -> None:
        for bus in self._buses:
            try:
                bus.shutdown()
            except Exception:  # pragma: no cover - best effort on teardown
                log.debug("bus shutdown failed", exc_info=True)
        self._buses.clear()

    def __enter__(self) -> VirtualRobot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- truth and control -------------------------------------------------
    def truth(self) -> dict[str, Any]:
        """Ground truth now: t_s (plant time), t_monotonic_s, x_m, y_m,
        theta_rad, v_mps, w_radps and per wheel (left, right) arrays
        wheel_omega_radps, wheel_angle_rad, slip, mu_available,
        contact_force_n, tau_nm (wheel torque applied in the last step)."""
        with self._lock:
            st = self._plant.state
            pose = np.array(st.pose, dtype=float)
            body = np.array(st.body, dtype=float)
            return {
                "t_s": float(st.t_s),
                "t_monotonic_s": self._clock(),
                "x_m": float(pose[0]),
                "y_m": float(pose[1]),
                "theta_rad": float(pose[2]),
                "v_mps": float(body[0]),
                "w_radps": float(body[1]),
                "wheel_omega_radps": np.array(st.wheel_omega, dtype=float),
                "wheel_angle_rad": np.array(st.wheel_angle, dtype=float),
                "slip": np.array(st.slip, dtype=float),
                "mu_available": np.array(st.mu_available, dtype=float),
                "contact_force_n": np.array(st.contact_force, dtype=float),
                "tau_nm": self._tau.copy(),
            }

    def reset(self, x_m: float = 0.0, y_m: float = 0.0, theta_rad: float = 0.0) -> None:
        """Put the robot at rest at (x_m, y_m, theta_rad); sensors restart."""
        pose = [float(x_m), float(y_m), float(theta_rad)]
        if not all(math.isfinite(p) for p in pose):
            raise ValueError(f"reset pose must be finite, got {pose!r}")
        with self._lock:
            self._plant.reset(pose, 0.0)
            self._sensors.reset(self._plant.state)
            self._meas_count = 0
            self._imu_prev = None
            self._imu_yaw = pose[2]
            self._imu_rate = 0.0
            self._publish_feedback_locked()

    def last_position_fix(self) -> tuple[float, float, float] | None:
        """The latest (t_monotonic_s, x_m, y_m), or None before the first."""
        with self._lock:
            return self._last_fix

    def stats(self) -> dict[str, Any]:
        """Counters: steps, overruns, skipped_periods (RateTimer), catchup_steps,
        lost_steps, latency_p99_us / latency_max_us (wake-up lateness),
        frames_sent (both drives), frames_sent_per_drive, frames_dropped,
        imu_packets_sent, position_fixes, running, error."""
        ts = self._timer.stats()
        states = [d.state() for d in self._drives]
        with self._lock:
            steps, catchup, lost, fixes, error = (
                self._steps, self._catchup, self._lost, self._fixes, self._error
            )
        return {
            "steps": steps,
            "overruns": int(ts.overruns),
            "skipped_periods": int(ts.skipped_periods),
            "catchup_steps": catchup,
            "lost_steps": lost,
            "latency_p99_us": float(ts.latency_p99_us),
            "latency_max_us": float(ts.latency_max_us),
            "frames_sent": sum(s.tx_frames for s in states),
            "frames_sent_per_drive": tuple(s.tx_frames for s in states),
            "frames_dropped": sum(s.tx_dropped for s in states),
            "imu_packets_sent": self._imu.counters().packets_sent,
            "position_fixes": fixes,
            "running": self.running,
            "error": error,
        }

    # -- fault injection -----------------------------------------------------
    def _drive(self, i: int) -> VirtualODrive:
        if isinstance(i, bool) or i not in (0, 1):
            raise IndexError(f"drive index must be 0 (left) or 1 (right), got {i!r}")
        return self._drives[i]

    def silence_drive(self, i: int, on: bool = True) -> None:
        """Stop (on=True) or resume all transmission of drive ``i``; it still obeys."""
        self._drive(i).set_silent(on)

    def drop_frames(self, i: int, fraction: float) -> None:
        """Drive ``i`` drops this fraction (0..1) of its transmitted frames."""
        self._drive(i).set_drop_fraction(fraction)

    def delay_frames(self, i: int, s: float) -> None:
        """Drive ``i`` delays every transmitted frame by ``s`` seconds (0 = off)."""
        self._drive(i).set_tx_delay(s)

    def inject_bad_frame(self, i: int, kind: str = "short") -> can.Message:
        """Drive ``i`` sends one malformed frame (see ``BAD_FRAME_KINDS``)."""
        return self._drive(i).inject_bad_frame(kind)

    def force_drive_error(
        self, i: int, error: ODriveError | int | str, *, persistent: bool = False
    ) -> ODriveError:
        """Raise an ODrive error on drive ``i`` (disarms it); ``error`` may be a
        name such as ``"DRV_FAULT"``. Returns the error raised."""
        if self.protocol == "cia402":
            try:
                code = int(error, 0) if isinstance(error, str) else int(error)
            except ValueError:
                raise ValueError(f"a CiA 402 drive takes an EMCY code (e.g. 0x2310), got "
                                 f"{error!r}") from None
            if not 0 < code <= 0xFFFF:
                raise ValueError(f"an EMCY code is 0x0001..0xFFFF, got {error!r}")
            self._drive(i).force_error(code)  # type: ignore[call-arg]
            return code  # type: ignore[return-value]
        err = parse_odrive_error(error)
        self._drive(i).force_error(err, persistent=persistent)
        return err

    def send_error_frame(self, classes: int, data: bytes = bytes(8)) -> None:
        """Put a SocketCAN error frame (firmware_io.can_errors: ``classes`` =
        CAN_ERR_* bits of its id, ``data`` its 8 bytes) on the bus, as a CAN
        controller reports trouble: for tests of the daemon's bus health."""
        self._buses[0].send(can.Message(arbitration_id=classes, is_error_frame=True,
                                        is_extended_id=True, data=data, check=False))

    def release_drive_error(self, i: int, error: ODriveError | int | str) -> None:
        """End a persistent forced error (it stays latched until Clear_Errors)."""
        self._drive(i).release_error(parse_odrive_error(error))

    def transient_drive_error(self, i: int, error: ODriveError | int | str) -> ODriveError:
        """Drive ``i`` disarms for ``error`` which is over at once (see
        VirtualODrive.force_transient_error): IDLE without active errors,
        the error in its disarm reason. Returns the error."""
        err = parse_odrive_error(error)
        self._drive(i).force_transient_error(err)
        return err

    def unplug_imu(self) -> None:
        """Close the IMU pty and remove its link (the reader sees a disconnect)."""
        self._imu.unplug()

    def replug_imu(self) -> str:
        """New IMU pty behind the same link; returns the new /dev/pts path."""
        return self._imu.replug()

    def inject_imu_garbage(self, n: int = 16) -> bytes:
        """Write ``n`` random non-sync bytes into the IMU stream now."""
        if int(n) < 0:
            raise ValueError(f"garbage byte count must be >= 0, got {n!r}")
        return self._imu.inject_garbage(int(n))

    # -- physics thread ------------------------------------------------------
    def _publish_feedback_locked(self) -> None:
        # Feedback before the first step (and after reset): the sensor model's
        # view of the current state, without advancing it.
        st = self._plant.state
        angle = np.array(st.wheel_angle, dtype=float)
        omega = np.array(st.wheel_omega, dtype=float)
        k = self.gear_ratio / _TWO_PI
        for i, drive in enumerate(self._drives):
            d = self.directions[i]
            drive.set_feedback(d * angle[i] * k, d * omega[i] * k)

    def _step_locked(self, t_monotonic_s: float) -> tuple[float, float, float] | None:
        g = self.gear_ratio
        tau = self._tau
        for i, drive in enumerate(self._drives):
            tau[i] = self.directions[i] * drive.torque_command() * g
        self._plant.step(tau, self.dt_s)
        st = self._plant.state
        m = self._sensors.measure(st, self.dt_s)
        angle = m.wheel_angle_rad
        speed = m.wheel_speed_radps
        k = g / _TWO_PI
        for i, drive in enumerate(self._drives):
            d = self.directions[i]
            drive.set_feedback(d * float(angle[i]) * k, d * float(speed[i]) * k)
        self._imu_yaw = float(m.yaw_rad)
        self._imu_rate = float(m.yaw_rate_radps)
        fix = None
        if self._meas_count % self.position_period_steps == 0:
            pos = m.position_m
            fix = (t_monotonic_s, float(pos[0]), float(pos[1]))
            self._last_fix = fix
            self._fixes += 1
        self._meas_count += 1
        self._steps += 1
        return fix

    def deliver_frames(self) -> None:
        """Lockstep: hand the frames on the bus to the drives now, without a
        plant step or time passing. A host's SDO request at start-up is
        answered this way (a virtual CiA 402 node answers when its frame
        reaches it); cyclic frames wait for :meth:`step`."""
        if not self.lockstep:
            raise RuntimeError("deliver_frames() is for a lockstep VirtualRobot")
        poller = self._poller
        assert poller is not None
        while poller.poll() >= poller.max_frames:
            pass

    def step(self) -> None:
        """Lockstep: one physics period ending at the clock's present instant.

        In order: the frames the host sent since the last step reach the
        drives; the plant advances one period under the drives' torque; the
        sensors sample it and the drives hold the new feedback; each drive
        does its timing duties (watchdog, cyclic frames onto the bus); the
        IMU writes its burst if one is due; a position fix due now goes to
        ``on_position_fix`` in this thread. Nothing runs in between, so the
        same steps give the same frames, bytes and fixes every run.
        """
        if not self.lockstep:
            raise RuntimeError("step() is for a lockstep VirtualRobot (lockstep=True)")
        if not self._started or self._stopped:
            raise RuntimeError("start() the VirtualRobot before stepping it")
        now = self._clock()
        poller = self._poller
        assert poller is not None
        while poller.poll() >= poller.max_frames:
            pass
        with self._lock:
            fix = self._step_locked(now)
        for target in self._tick_targets:
            target.tick(now)
        self._imu.tick(now)
        cb = self.on_position_fix
        if fix is not None and cb is not None:
            cb(*fix)

    def _run(self) -> None:
        timer = self._timer
        now_ns = type(timer).now_ns
        period_ns = int(timer.period_s * 1e9 + 0.5)
        t0_ns = now_ns()
        timer.start()
        done = 0  # periods accounted for (stepped or lost) since t0
        try:
            while not self._stop.is_set():
                timer.wait()
                due = (now_ns() - t0_ns) // period_ns
                n = max(1, due - done)
                lost = 0
                if n > self.max_catchup_steps:
                    lost = n - self.max_catchup_steps
                    done += lost
                    n = self.max_catchup_steps
                fixes = []
                with self._lock:
                    self._lost += lost
                    self._catchup += n - 1
                    for _ in range(n):
                        done += 1
                        fix = self._step_locked((t0_ns + done * period_ns) * 1e-9)
                        if fix is not None:
                            fixes.append(fix)
                if fixes:
                    with self._fix_cond:
                        self._fix_queue.extend(fixes)
                        self._fix_cond.notify()
        except Exception as exc:
            msg = " ".join(str(exc).split()) or type(exc).__name__
            with self._lock:
                self._error = msg
            log.exception("virtual robot physics stopped: %s", msg)

    def _deliver_fixes(self) -> None:
        warned = False
        while True:
            with self._fix_cond:
                while not self._fix_queue and not self._stop.is_set():
                    self._fix_cond.wait(0.1)
                if self._stop.is_set():
                    return
                batch = list(self._fix_queue)
                self._fix_queue.clear()
            cb = self.on_position_fix
            if cb is None:
                continue
            for t, x, y in batch:
                try:
                    cb(t, x, y)
                except Exception:
                    if not warned:
                        log.exception("on_position_fix callback failed (logged once)")
                        warned = True

    # -- IMU source (IMU writer thread) --------------------------------------
    def _imu_sample(self) -> tuple[float, float]:
        with self._lock:
            yaw, rate = self._imu_yaw, self._imu_rate
            st = self._plant.state
            t = float(st.t_s)
            body = st.body
            v, w = float(body[0]), float(body[1])
            prev = self._imu_prev
            self._imu_prev = (t, v)
        ax = 0.0
        if prev is not None and t > prev[0]:
            ax = (v - prev[1]) / (t - prev[0])
        ay = v * w
        clamp = _ACCEL_CLAMP_M_S2
        self._imu.set_state(
            accel_m_s2=(min(max(ax, -clamp), clamp), min(max(ay, -clamp), clamp),
                        _STANDARD_GRAVITY)
        )
        return yaw, min(max(rate, -_RATE_CLAMP_RAD_S), _RATE_CLAMP_RAD_S)


def parse_odrive_error(error: ODriveError | int | str) -> ODriveError:
    """An ODrive error from a member, an int, or a name / ``A|B`` / hex string."""
    if isinstance(error, ODriveError):
        return error
    if isinstance(error, bool):
        raise ValueError(f"not an ODrive error: {error!r}")
    if isinstance(error, int):
        return ODriveError(error)
    text = str(error).strip()
    value = ODriveError.NONE
    for part in filter(None, (p.strip() for p in text.split("|"))):
        name = part.upper()
        if name in ODriveError.__members__:
            value |= ODriveError[name]
            continue
        try:
            value |= ODriveError(int(part, 0))
        except ValueError:
            known = ", ".join(n for n in ODriveError.__members__ if n != "NONE")
            raise ValueError(f"unknown ODrive error {part!r} (one of {known})") from None
    if not value:
        raise ValueError(f"no ODrive error given in {text!r}")
    return value


__all__ = [
    "CIA402_NODES",
    "DEFAULT_GEAR_RATIO",
    "DRIVE_PROTOCOLS",
    "DEFAULT_WHEEL_RADIUS_M",
    "NODE_IDS",
    "PositionFixCallback",
    "VirtualRobot",
    "parse_odrive_error",
]
