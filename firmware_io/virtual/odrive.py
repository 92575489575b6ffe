"""Firmware-side emulation of one ODrive axis (CAN Simple, firmware 0.6).

``VirtualODrive`` answers on a python-can bus exactly what a host depends
on: the axis state machine, controller modes, torque setpoint and limits, the
watchdog, Estop, Clear_Errors, cyclic Heartbeat / encoder estimates (and
optionally Get_Error, Get_Torques, Get_Bus_Voltage_Current), and RTR requests.

The plant is not simulated here. Whoever simulates it calls
``set_feedback(pos_rev, vel_rev_s)`` (motor side) and reads
``torque_command()`` (motor-side N m actually applied: 0 unless in
CLOSED_LOOP_CONTROL and in torque or velocity control).

Behaviour (documented simplifications of the real firmware):

* Requesting CLOSED_LOOP_CONTROL with active errors leaves the axis IDLE with
  procedure_result DISARMED and the active errors copied into disarm_reason;
  without calibration (``calibrated=False``) the result is NOT_CALIBRATED.
  Entering closed loop feeds the watchdog; the procedure result is BUSY while
  in closed loop, CANCELLED after a requested IDLE, DISARMED after an error.
* Calibration requests (full, motor, encoder offset/index/dir-find, hall)
  show the requested state for ``calibration_time_s`` and then return to
  IDLE with SUCCESS and ``calibrated = True``. STARTUP_SEQUENCE succeeds at
  once. Other states (LOCKIN_SPIN, HOMING, ...) give INVALID_STATE.
* Any error (watchdog, Estop, forced fault) disarms: IDLE, torque 0.
  Estop latches ESTOP_REQUESTED until Clear_Errors; Clear_Errors clears all
  active errors (except persistent forced faults) and disarm_reason.
* Torque control: torque = input_torque, limited by the velocity limiter
  (``torque_mode_vel_limit``: clamp to ``[(-vel_limit - vel) * vel_gain,
  (vel_limit - vel) * vel_gain]`` as the firmware does) and by
  ``min(torque_limit_nm, current_limit_a * torque_constant_nm_a)``.
  Velocity control is a proportional loop ``vel_gain * (input_vel - vel) +
  torque_ff`` with the same torque limit. Voltage and position control
  produce no torque here. Input modes other than INACTIVE act as PASSTHROUGH.
* Watchdog (off by default, like the firmware): in CLOSED_LOOP_CONTROL, when
  no Set_Input_Torque/Set_Input_Vel arrived for ``watchdog_timeout_s`` the
  axis disarms with WATCHDOG_TIMER_EXPIRED. The check runs in the timing
  thread, which wakes at the watchdog deadline.

Fault injection: ``set_silent``, ``set_drop_fraction``, ``set_tx_delay``,
``inject_bad_frame``, ``force_error`` / ``release_error``,
``force_transient_error`` (disarms; only the disarm reason keeps the error).
"""

from __future__ import annotations

import collections
import logging
import math
import random
import struct
import threading
import time
from dataclasses import dataclass

import can

from firmware_io.bus import ListenerAttachment
from firmware_io.clock import Clock
from firmware_io.errors import FrameError
from firmware_io.odrive.codec import (
    AxisState,
    BusVoltageCurrent,
    ClearErrors,
    ControlMode,
    EncoderEstimates,
    Estop,
    GetError,
    Heartbeat,
    InputMode,
    ODriveError,
    ProcedureResult,
    RemoteRequest,
    SetAxisState,
    SetControllerMode,
    SetInputTorque,
    SetInputVel,
    SetLimits,
    Torques,
    _check_node,
    _Frame,
    decode,
)

log = logging.getLogger("firmware_io.virtual.odrive")

_CALIBRATION_STATES = frozenset(
    {
        AxisState.FULL_CALIBRATION_SEQUENCE,
        AxisState.MOTOR_CALIBRATION,
        AxisState.ENCODER_INDEX_SEARCH,
        AxisState.ENCODER_OFFSET_CALIBRATION,
        AxisState.ENCODER_DIR_FIND,
        AxisState.ENCODER_HALL_POLARITY_CALIBRATION,
        AxisState.ENCODER_HALL_PHASE_CALIBRATION,
    }
)
BAD_FRAME_KINDS = ("short", "truncated", "nan", "unknown_cmd", "bad_enum")
UNKNOWN_AXIS_STATE = 99  # "bad_enum": an axis state no firmware defines


@dataclass(frozen=True)
class VirtualODriveState:
    """Snapshot of the emulated drive (for tests and the virtual robot)."""

    node_id: int
    axis_state: AxisState
    procedure_result: ProcedureResult
    control_mode: ControlMode
    input_mode: InputMode
    active_errors: ODriveError
    disarm_reason: ODriveError
    input_torque_nm: float
    input_vel_rev_s: float
    torque_command_nm: float
    velocity_limit_rev_s: float
    current_limit_a: float
    torque_limit_nm: float
    watchdog_enabled: bool
    watchdog_timeout_s: float
    watchdog_expired_at: float | None
    last_feed_at: float | None
    calibrated: bool
    identify: bool
    pos_rev: float
    vel_rev_s: float
    rx_frames: int
    rx_malformed: int
    tx_frames: int
    tx_dropped: int
    tx_errors: int


class _Listener(can.Listener):
    def __init__(self, drive: VirtualODrive) -> None:
        self._drive = drive

    def on_message_received(self, msg: can.Message) -> None:
        self._drive._on_message(msg)

    def on_error(self, exc: Exception) -> None:
        log.warning("virtual ODrive %d: receive error: %s", self._drive.node_id, exc)

    def stop(self) -> None:
        pass


class VirtualODrive:
    """One emulated ODrive axis on ``bus`` (give each drive its own bus object,
    as each real drive has its own transceiver; or share a Notifier)."""

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int,
        *,
        heartbeat_period_s: float = 0.1,
        encoder_period_s: float = 0.01,
        error_period_s: float = 0.0,
        torques_period_s: float = 0.0,
        bus_period_s: float = 0.0,
        watchdog_enabled: bool = False,
        watchdog_timeout_s: float = 0.0,
        torque_constant_nm_a: float = 0.04,
        current_limit_a: float = 10.0,
        torque_limit_nm: float = math.inf,
        velocity_limit_rev_s: float = 2.0,
        torque_mode_vel_limit: bool = True,
        vel_gain_nm_per_rev_s: float = 0.1667,
        bus_voltage_v: float = 24.0,
        calibrated: bool = True,
        calibration_time_s: float = 0.0,
        notifier: can.Notifier | None = None,
        seed: int | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        _check_node(node_id)
        for name, value in (
            ("heartbeat_period_s", heartbeat_period_s),
            ("encoder_period_s", encoder_period_s),
            ("error_period_s", error_period_s),
            ("torques_period_s", torques_period_s),
            ("bus_period_s", bus_period_s),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0 (0 disables), got {value!r}")
        self.bus = bus
        self.node_id = node_id
        self._periods = {
            "heartbeat": heartbeat_period_s,
            "encoder": encoder_period_s,
            "error": error_period_s,
            "torques": torques_period_s,
            "bus": bus_period_s,
        }
        self._lock = threading.RLock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._attachment: ListenerAttachment | None = None
        self._next_due: dict[str, float] = {}
        self._notifier = notifier
        self._rng = random.Random(seed)
        self._clock = clock
        # configuration
        self.torque_constant_nm_a = float(torque_constant_nm_a)
        self._torque_limit = float(torque_limit_nm)
        self._current_limit = float(current_limit_a)
        self._vel_limit = float(velocity_limit_rev_s)
        self.torque_mode_vel_limit = bool(torque_mode_vel_limit)
        self.vel_gain = float(vel_gain_nm_per_rev_s)
        self.calibration_time_s = float(calibration_time_s)
        self._watchdog_enabled = bool(watchdog_enabled)
        self._watchdog_timeout = float(watchdog_timeout_s)
        # drive state
        self._state = AxisState.IDLE
        self._result = ProcedureResult.SUCCESS
        self._control_mode = ControlMode.POSITION  # firmware default
        self._input_mode = InputMode.PASSTHROUGH
        self._active = ODriveError.NONE
        self._disarm_reason = ODriveError.NONE
        self._persistent = ODriveError.NONE
        self._input_torque = 0.0
        self._input_vel = 0.0
        self._torque_ff = 0.0
        self._calibrated = bool(calibrated)
        self._busy_until: float | None = None
        self._identify = False
        self._last_feed: float | None = None
        self._watchdog_expired_at: float | None = None
        self._pos = 0.0
        self._vel = 0.0
        self._bus_voltage = float(bus_voltage_v)
        # fault injection
        self._silent = False
        self._drop_fraction = 0.0
        self._delay = 0.0
        self._delayed: collections.deque[tuple[float, can.Message]] = collections.deque()
        # counters
        self._rx = 0
        self._rx_malformed = 0
        self._tx = 0
        self._tx_dropped = 0
        self._tx_errors = 0

    # -- lifecycle ---------------------------------------------------------
    def start(self, *, threaded: bool = True) -> VirtualODrive:
        """Attach to the bus and start the timing thread. With
        ``threaded=False`` (lockstep runs) nothing runs by itself: the owner
        delivers frames through ``notifier`` (a BusPoller it polls) and calls
        :meth:`tick` once per step."""
        if self._thread is not None or self._attachment is not None:
            return self
        self._stop.clear()
        self._attachment = ListenerAttachment(self.bus, _Listener(self), self._notifier)
        self._next_due = {k: self._clock() for k, p in self._periods.items() if p > 0}
        if threaded:
            self._thread = threading.Thread(
                target=self._run, name=f"virtual-odrive-{self.node_id}", daemon=True
            )
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._attachment is not None:
            self._attachment.detach()
            self._attachment = None

    def __enter__(self) -> VirtualODrive:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- plant coupling ----------------------------------------------------
    def set_feedback(self, pos_rev: float, vel_rev_s: float) -> None:
        """Motor-side position [rev] and velocity [rev/s] from the plant."""
        with self._lock:
            self._pos = float(pos_rev)
            self._vel = float(vel_rev_s)

    def set_bus_voltage(self, volts: float) -> None:
        with self._lock:
            self._bus_voltage = float(volts)

    def torque_limit(self) -> float:
        """Effective torque limit [N m]: min(torque_limit, current_limit * Kt)."""
        with self._lock:
            return min(self._torque_limit, self._current_limit * self.torque_constant_nm_a)

    def torque_command(self) -> float:
        """Motor-side torque [N m] the power stage applies now."""
        with self._lock:
            return self._torque_command_locked()

    def _torque_command_locked(self) -> float:
        if self._state != AxisState.CLOSED_LOOP_CONTROL:
            return 0.0
        limit = min(self._torque_limit, self._current_limit * self.torque_constant_nm_a)
        vel = self._vel if math.isfinite(self._vel) else 0.0
        if self._control_mode == ControlMode.TORQUE:
            torque = self._input_torque
            if self.torque_mode_vel_limit and math.isfinite(self._vel_limit):
                lo = (-self._vel_limit - vel) * self.vel_gain
                hi = (self._vel_limit - vel) * self.vel_gain
                torque = min(max(torque, lo), hi)
        elif self._control_mode == ControlMode.VELOCITY:
            target = self._input_vel
            if math.isfinite(self._vel_limit):
                target = min(max(target, -self._vel_limit), self._vel_limit)
            torque = self.vel_gain * (target - vel) + self._torque_ff
        else:
            return 0.0
        return min(max(torque, -limit), limit)

    # -- configuration / inspection ---------------------------------------
    def configure_watchdog(self, enabled: bool, timeout_s: float) -> None:
        if enabled and not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"watchdog timeout must be > 0, got {timeout_s!r}")
        with self._lock:
            self._watchdog_enabled = bool(enabled)
            self._watchdog_timeout = float(timeout_s)
            self._last_feed = self._clock()
        self._wake.set()

    def state(self) -> VirtualODriveState:
        with self._lock:
            return VirtualODriveState(
                node_id=self.node_id,
                axis_state=self._state,
                procedure_result=self._result,
                control_mode=self._control_mode,
                input_mode=self._input_mode,
                active_errors=self._active,
                disarm_reason=self._disarm_reason,
                input_torque_nm=self._input_torque,
                input_vel_rev_s=self._input_vel,
                torque_command_nm=self._torque_command_locked(),
                velocity_limit_rev_s=self._vel_limit,
                current_limit_a=self._current_limit,
                torque_limit_nm=min(
                    self._torque_limit, self._current_limit * self.torque_constant_nm_a
                ),
                watchdog_enabled=self._watchdog_enabled,
                watchdog_timeout_s=self._watchdog_timeout,
                watchdog_expired_at=self._watchdog_expired_at,
                last_feed_at=self._last_feed,
                calibrated=self._calibrated,
                identify=self._identify,
                pos_rev=self._pos,
                vel_rev_s=self._vel,
                rx_frames=self._rx,
                rx_malformed=self._rx_malformed,
                tx_frames=self._tx,
                tx_dropped=self._tx_dropped,
                tx_errors=self._tx_errors,
            )

    # -- fault injection ---------------------------------------------------
    def set_silent(self, silent: bool = True) -> None:
        """Stop (or resume) all transmission; reception and control go on."""
        with self._lock:
            self._silent = bool(silent)

    def set_drop_fraction(self, fraction: float) -> None:
        """Drop this fraction (0..1) of transmitted frames at random."""
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"drop fraction must be in [0, 1], got {fraction!r}")
        with self._lock:
            self._drop_fraction = float(fraction)

    def set_tx_delay(self, delay_s: float) -> None:
        """Delay every transmitted frame by ``delay_s`` (order preserved)."""
        if not (math.isfinite(delay_s) and delay_s >= 0):
            raise ValueError(f"delay must be >= 0, got {delay_s!r}")
        with self._lock:
            self._delay = float(delay_s)

    def inject_bad_frame(self, kind: str = "short") -> can.Message:
        """Send one malformed frame from this node, bypassing silence/drop/delay.

        kinds: "short" (7-byte heartbeat), "truncated" (5-byte encoder
        estimate), "nan" (encoder estimate with NaN), "unknown_cmd" (cmd 0x1E),
        "bad_enum" (heartbeat with axis state 99, which no firmware defines,
        carrying the drive's active errors: a well-formed frame the host must
        deliver, not drop).
        Returns the message sent.
        """
        base = self.node_id << 5
        if kind == "short":
            msg = can.Message(arbitration_id=base | 0x01, data=bytes(7), is_extended_id=False)
        elif kind == "truncated":
            msg = can.Message(arbitration_id=base | 0x09, data=bytes(5), is_extended_id=False)
        elif kind == "nan":
            data = struct.pack("<ff", math.nan, 0.0)
            msg = can.Message(arbitration_id=base | 0x09, data=data, is_extended_id=False)
        elif kind == "unknown_cmd":
            msg = can.Message(arbitration_id=base | 0x1E, data=bytes(8), is_extended_id=False)
        elif kind == "bad_enum":
            with self._lock:
                active = int(self._active)
            data = struct.pack("<IBBBx", active, UNKNOWN_AXIS_STATE, 0, 0)
            msg = can.Message(arbitration_id=base | 0x01, data=data, is_extended_id=False)
        else:
            raise ValueError(f"unknown bad frame kind {kind!r} (one of {BAD_FRAME_KINDS})")
        self._send_now(msg)
        return msg

    def force_error(self, error: ODriveError | int, *, persistent: bool = False) -> None:
        """Raise ``error`` as the firmware would (disarms). A persistent error
        comes back after Clear_Errors until :meth:`release_error`."""
        error = ODriveError(int(error))
        with self._lock:
            if persistent:
                self._persistent |= error
            self._raise_locked(error)

    def force_transient_error(self, error: ODriveError | int) -> None:
        """An error whose condition is over by the next message (a bus
        voltage dip that recovered): the axis disarms with ``error`` as its
        disarm reason, and ``error`` is no longer active. The next heartbeat
        shows IDLE without errors; only Get_Error says why."""
        error = ODriveError(int(error))
        with self._lock:
            before = self._active
            self._raise_locked(error)
            self._active = ODriveError(int(before) | int(self._persistent))

    def release_error(self, error: ODriveError | int) -> None:
        """End a persistent forced error (it stays latched until Clear_Errors)."""
        with self._lock:
            self._persistent &= ~ODriveError(int(error))

    # -- transmission ------------------------------------------------------
    def _transmit(self, frame: _Frame) -> None:
        arb_id, data = frame.encode()
        msg = can.Message(arbitration_id=arb_id, data=data, is_extended_id=False)
        with self._lock:
            if self._silent or (
                self._drop_fraction > 0.0 and self._rng.random() < self._drop_fraction
            ):
                self._tx_dropped += 1
                return
            if self._delay > 0.0:
                self._delayed.append((self._clock() + self._delay, msg))
                self._wake.set()
                return
        self._send_now(msg)

    def _send_now(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            with self._lock:
                self._tx_errors += 1
            log.debug("virtual ODrive %d: send failed: %s", self.node_id, exc)
            return
        with self._lock:
            self._tx += 1

    def _frame(self, kind: str) -> _Frame:
        with self._lock:
            if kind == "heartbeat":
                return Heartbeat(self.node_id, self._active, self._state, self._result, False)
            if kind == "encoder":
                return EncoderEstimates(self.node_id, _finite(self._pos), _finite(self._vel))
            if kind == "error":
                return GetError(self.node_id, self._active, self._disarm_reason)
            torque = self._torque_command_locked()
            if kind == "torques":
                target = self._input_torque if self._control_mode == ControlMode.TORQUE else torque
                return Torques(self.node_id, target, torque)
            if kind == "bus":
                power = torque * _finite(self._vel) * 2.0 * math.pi
                current = power / self._bus_voltage if self._bus_voltage > 0 else 0.0
                return BusVoltageCurrent(self.node_id, _finite(self._bus_voltage), _finite(current))
        raise ValueError(kind)

    # -- reception ---------------------------------------------------------
    def _on_message(self, msg: can.Message) -> None:
        # Notifier thread; never raises.
        try:
            if msg.is_error_frame or msg.is_extended_id:
                return
            if (msg.arbitration_id >> 5) != self.node_id:
                return
            try:
                frame = decode(msg.arbitration_id, msg.data, msg.is_remote_frame)
            except FrameError as exc:
                with self._lock:
                    self._rx_malformed += 1
                log.debug("virtual ODrive %d: ignored frame: %s", self.node_id, exc)
                return
            with self._lock:
                self._rx += 1
            self._handle(frame, self._clock())
        except Exception:  # pragma: no cover - keep the Notifier alive
            log.exception("virtual ODrive %d: error handling frame", self.node_id)

    def _handle(self, frame: _Frame | RemoteRequest, now: float) -> None:
        if isinstance(frame, RemoteRequest):
            kind = {0x03: "error", 0x09: "encoder", 0x17: "bus", 0x1C: "torques"}.get(
                frame.cmd_id)
            if kind is not None:  # the other requests are not served here yet
                self._transmit(self._frame(kind))
            return
        with self._lock:
            if isinstance(frame, SetInputTorque):
                if self._input_mode != InputMode.INACTIVE:
                    self._input_torque = frame.torque_nm
                self._last_feed = now
            elif isinstance(frame, SetInputVel):
                if self._input_mode != InputMode.INACTIVE:
                    self._input_vel = frame.vel_rev_s
                    self._torque_ff = frame.torque_ff_nm
                self._last_feed = now
            elif isinstance(frame, SetAxisState):
                self._request_state_locked(frame.requested_state, now)
            elif isinstance(frame, SetControllerMode):
                # A mode this firmware does not know is not applied (the
                # codec delivers it as a plain int).
                if isinstance(frame.control_mode, ControlMode) and \
                        isinstance(frame.input_mode, InputMode):
                    self._control_mode = frame.control_mode
                    self._input_mode = frame.input_mode
            elif isinstance(frame, SetLimits):
                self._vel_limit = frame.velocity_limit_rev_s
                self._current_limit = frame.current_limit_a
            elif isinstance(frame, Estop):
                self._raise_locked(ODriveError.ESTOP_REQUESTED)
            elif isinstance(frame, ClearErrors):
                self._active = ODriveError(int(self._persistent))
                self._disarm_reason = ODriveError.NONE
                self._watchdog_expired_at = None
                self._identify = bool(frame.identify)
                if self._result == ProcedureResult.DISARMED and not self._active:
                    self._result = ProcedureResult.SUCCESS
            # Frames a drive sends (another node with our id) are ignored.
        self._wake.set()

    def _request_state_locked(self, requested: AxisState | int, now: float) -> None:
        if requested == AxisState.IDLE:
            if self._state == AxisState.CLOSED_LOOP_CONTROL or self._busy_until is not None:
                self._result = ProcedureResult.CANCELLED
            self._state = AxisState.IDLE
            self._busy_until = None
            return
        if self._active:
            self._disarm_reason |= self._active
            self._disarm_locked(ProcedureResult.DISARMED)
            return
        if requested == AxisState.CLOSED_LOOP_CONTROL:
            if not self._calibrated:
                self._state = AxisState.IDLE
                self._result = ProcedureResult.NOT_CALIBRATED
                return
            self._state = AxisState.CLOSED_LOOP_CONTROL
            self._result = ProcedureResult.BUSY
            self._busy_until = None
            self._last_feed = now
            return
        if requested in _CALIBRATION_STATES:
            if self.calibration_time_s > 0:
                self._state = requested
                self._result = ProcedureResult.BUSY
                self._busy_until = now + self.calibration_time_s
            else:
                self._finish_calibration_locked()
            return
        if requested == AxisState.STARTUP_SEQUENCE:
            self._state = AxisState.IDLE
            self._result = ProcedureResult.SUCCESS
            return
        self._result = ProcedureResult.INVALID_STATE

    def _finish_calibration_locked(self) -> None:
        self._state = AxisState.IDLE
        self._result = ProcedureResult.SUCCESS
        self._calibrated = True
        self._busy_until = None

    def _disarm_locked(self, result: ProcedureResult) -> None:
        if self._state != AxisState.IDLE or self._busy_until is not None:
            result = ProcedureResult.DISARMED
        self._state = AxisState.IDLE
        self._busy_until = None
        self._result = result

    def _raise_locked(self, error: ODriveError) -> None:
        self._active |= error
        self._disarm_reason |= error
        self._disarm_locked(ProcedureResult.DISARMED)

    def tick(self, now: float) -> float:
        """The firmware's timing duties at ``now`` [s on the drive's clock]:
        watchdog, calibration, delayed frames, cyclic messages. Returns the
        instant the next duty falls due."""
        wake_at = now + 0.05
        due_msgs: list[can.Message] = []
        with self._lock:
            # watchdog
            if (
                self._watchdog_enabled
                and self._state == AxisState.CLOSED_LOOP_CONTROL
                and self._last_feed is not None
            ):
                deadline = self._last_feed + self._watchdog_timeout
                if now >= deadline:
                    self._watchdog_expired_at = now
                    self._raise_locked(ODriveError.WATCHDOG_TIMER_EXPIRED)
                else:
                    wake_at = min(wake_at, deadline)
            # calibration in progress
            if self._busy_until is not None:
                if now >= self._busy_until:
                    self._finish_calibration_locked()
                else:
                    wake_at = min(wake_at, self._busy_until)
            # delayed frames
            while self._delayed and self._delayed[0][0] <= now:
                due_msgs.append(self._delayed.popleft()[1])
            if self._delayed:
                wake_at = min(wake_at, self._delayed[0][0])
        for msg in due_msgs:
            self._send_now(msg)
        next_due = self._next_due
        for kind, due in list(next_due.items()):
            if now >= due:
                try:
                    self._transmit(self._frame(kind))
                except Exception:  # pragma: no cover - keep the drive ticking
                    log.exception("virtual ODrive %d: cannot send %s", self.node_id, kind)
                period = self._periods[kind]
                due += period
                if due < now:  # fell behind (e.g. a GC pause): don't burst
                    due = now + period
                next_due[kind] = due
            wake_at = min(wake_at, next_due[kind])
        return wake_at

    # -- timing thread -----------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.clear()
            wake_at = self.tick(self._clock())
            timeout = wake_at - self._clock()
            if timeout > 0:
                self._wake.wait(timeout)


_F32_MAX = 3.4028234663852886e38


def _finite(x: float) -> float:
    """Clamp to a finite float32 (a plant that blew up must not kill the drive)."""
    if not math.isfinite(x):
        return 0.0
    return min(max(x, -_F32_MAX), _F32_MAX)


__all__ = ["BAD_FRAME_KINDS", "VirtualODrive", "VirtualODriveState"]
