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
  torque_ff`` with the same torque limit. Voltage control
  produce no torque here; position control is the cascade below. Input
  modes other than INACTIVE act as PASSTHROUGH.
* Watchdog (off by default, like the firmware): in CLOSED_LOOP_CONTROL, when
  no Set_Input_Torque/Set_Input_Vel arrived for ``watchdog_timeout_s`` the
  axis disarms with WATCHDOG_TIMER_EXPIRED. The check runs in the timing
  thread, which wakes at the watchdog deadline.

* Every RTR-requestable message is answered (Get_Version, Get_Error,
  Get_Encoder_Estimates, Get_Iq, Get_Temperature, Get_Bus_Voltage_Current,
  Get_Torques, Get_Powers, Address), and Iq, temperature and powers can be
  cyclic too (``*_period_s``; the ``axis0.config.can.*_msg_rate_ms``
  endpoints set every period).
* Plant-derived values: Iq = torque / torque constant (an ideal current
  loop); copper loss 1.5 Iq^2 R in the motor (``phase_resistance_ohm``) and
  1.5 Iq^2 ``fet_resistance_ohm`` in the inverter heat each with a first-order
  thermal model (``*_thermal_resistance_k_w``, ``*_thermal_time_constant_s``)
  from ``ambient_c``; electrical power = mechanical + losses; bus current =
  electrical power / bus voltage. Between a temperature's lower and upper
  limit the current limit derates linearly to 0 (as the firmware does); above
  the upper limit the axis faults (INVERTER_OVER_TEMP / MOTOR_OVER_TEMP). A
  bus voltage under ``config.dc_bus_undervoltage_trip_level`` faults an armed
  axis with DC_BUS_UNDER_VOLTAGE.
* Position control: ``vel = pos_gain * (input_pos - pos) + vel_ff`` into the
  velocity loop above (Set_Input_Pos; feeds the watchdog like the other
  Set_Input_* frames). Set_Traj_*, Set_Pos_Gain, Set_Vel_Gains store their
  values; Set_Absolute_Position offsets the reported position.
* Parameters (SDO, RxSdo 0x04 / TxSdo 0x05): the endpoints of an
  :class:`~firmware_io.odrive.endpoints.EndpointTable` (default: the one
  slipd ships for firmware 0.6.10) are served from the drive's own state, so
  an SDO write changes behaviour (watchdog, modes, torque constant, limits,
  message rates). A READ is answered with TxSdo; a WRITE is not answered (the
  host reads back to verify). Unknown ids, read-only or wrong-typed writes
  and values a type cannot carry are ignored and counted (``sdo_refused``),
  unanswered: a documented simplification (the host sees no answer).
  Functions: ``save_configuration``, ``erase_configuration``, ``reboot``,
  ``clear_errors``, ``axis0.watchdog_feed``.
* Saved configuration: the construction arguments are the drive's saved
  configuration. Reboot (action 0, or the ``reboot`` function) restores it,
  dropping unsaved changes; SAVE_CONFIGURATION (Reboot action 1 or the
  ``save_configuration`` function) saves the present values, then reboots;
  ERASE_CONFIGURATION restores the construction defaults and reboots. Reboot
  and save are refused unless the axis is IDLE. A reboot clears errors and
  returns the axis to IDLE. ENTER_DFU_MODE (Reboot action 3 or
  Enter_DFU_Mode) makes the drive silent until :meth:`leave_dfu`.
* Address: an RTR for Address (or an empty Address frame), to this node or
  to the broadcast node 0x3F, is answered with the node id and serial
  number; an Address frame carrying this drive's serial number (or 0) moves
  it to the new node id.

Fault injection: ``set_silent``, ``set_drop_fraction``, ``set_tx_delay``,
``inject_bad_frame``, ``force_error`` / ``release_error``,
``force_transient_error`` (disarms; only the disarm reason keeps the error),
``set_sdo_fault``, ``set_temperatures``, ``set_bus_voltage``; misconfiguration:
``set_param`` (then ``save_configuration()`` to make it survive a reboot).
"""

from __future__ import annotations

import collections
import logging
import math
import random
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from firmware_io.bus import ListenerAttachment
from firmware_io.clock import Clock
from firmware_io.errors import FrameError
from firmware_io.odrive.codec import (
    Address,
    AxisState,
    BusVoltageCurrent,
    ClearErrors,
    ControlMode,
    EncoderEstimates,
    EnterDfuMode,
    Estop,
    GetError,
    Heartbeat,
    InputMode,
    Iq,
    ODriveError,
    Powers,
    ProcedureResult,
    Reboot,
    RebootAction,
    RemoteRequest,
    RxSdo,
    SdoOpcode,
    SetAbsolutePosition,
    SetAxisState,
    SetControllerMode,
    SetInputPos,
    SetInputTorque,
    SetInputVel,
    SetLimits,
    SetPosGain,
    SetTrajAccelLimits,
    SetTrajInertia,
    SetTrajVelLimit,
    SetVelGains,
    Temperature,
    Torques,
    TxSdo,
    Version,
    _check_node,
    _Frame,
    decode,
)
from firmware_io.odrive.endpoints import Endpoint, EndpointError, EndpointTable

log = logging.getLogger("hil.odrive")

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
SDO_FAULTS = ("silent", "wrong_endpoint", "bad_value", "short")
THERMAL_STEP_S = 0.01
BROADCAST_NODE_ID = 0x3F
# cyclic message kind -> its msg-rate endpoint
_RATE_ENDPOINTS = {
    "heartbeat": "axis0.config.can.heartbeat_msg_rate_ms",
    "encoder": "axis0.config.can.encoder_msg_rate_ms",
    "iq": "axis0.config.can.iq_msg_rate_ms",
    "error": "axis0.config.can.error_msg_rate_ms",
    "temperature": "axis0.config.can.temperature_msg_rate_ms",
    "bus": "axis0.config.can.bus_voltage_msg_rate_ms",
    "torques": "axis0.config.can.torques_msg_rate_ms",
    "powers": "axis0.config.can.powers_msg_rate_ms",
}
_RTR_KINDS = {
    Version.CMD_ID: "version", GetError.CMD_ID: "error", EncoderEstimates.CMD_ID: "encoder",
    Iq.CMD_ID: "iq", Temperature.CMD_ID: "temperature", BusVoltageCurrent.CMD_ID: "bus",
    Torques.CMD_ID: "torques", Powers.CMD_ID: "powers", Address.CMD_ID: "address",
}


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
    input_pos_rev: float = 0.0
    fet_temperature_c: float = 25.0
    motor_temperature_c: float = 25.0
    bus_voltage_v: float = 24.0
    reboots: int = 0
    saves: int = 0
    in_dfu: bool = False
    sdo_reads: int = 0
    sdo_writes: int = 0
    sdo_refused: int = 0
    rx_refused: int = 0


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
        iq_period_s: float = 0.0,
        temperature_period_s: float = 0.0,
        powers_period_s: float = 0.0,
        watchdog_enabled: bool = False,
        watchdog_timeout_s: float = 0.0,
        torque_constant_nm_a: float = 0.04,
        current_limit_a: float = 10.0,
        torque_limit_nm: float = math.inf,
        velocity_limit_rev_s: float = 2.0,
        torque_mode_vel_limit: bool = True,
        vel_gain_nm_per_rev_s: float = 0.1667,
        pos_gain_rev_s_per_rev: float = 20.0,
        control_mode: ControlMode = ControlMode.POSITION,  # firmware default
        input_mode: InputMode = InputMode.PASSTHROUGH,
        bus_voltage_v: float = 24.0,
        undervoltage_trip_v: float = 10.5,
        can_bitrate: int = 1_000_000,
        ambient_c: float = 25.0,
        phase_resistance_ohm: float = 0.05,
        fet_resistance_ohm: float = 0.01,
        motor_thermal_resistance_k_w: float = 1.5,
        motor_thermal_time_constant_s: float = 120.0,
        fet_thermal_resistance_k_w: float = 4.0,
        fet_thermal_time_constant_s: float = 30.0,
        fet_temp_limits_c: tuple[float, float] = (100.0, 120.0),
        motor_temp_limits_c: tuple[float, float] = (100.0, 120.0),
        firmware_version: tuple[int, int, int] = (0, 6, 10),
        hardware_version: tuple[int, int, int] = (6, 2, 0),
        serial_number: int | None = None,
        endpoints: EndpointTable | None = None,
        calibrated: bool = True,
        calibration_time_s: float = 0.0,
        notifier: can.Notifier | None = None,
        seed: int | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        _check_node(node_id)
        periods = {
            "heartbeat": heartbeat_period_s,
            "encoder": encoder_period_s,
            "error": error_period_s,
            "torques": torques_period_s,
            "bus": bus_period_s,
            "iq": iq_period_s,
            "temperature": temperature_period_s,
            "powers": powers_period_s,
        }
        for kind, value in periods.items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{kind}_period_s must be >= 0 (0 disables), got {value!r}")
        self.bus = bus
        self.node_id = node_id
        self._periods = dict(periods)
        self._lock = threading.RLock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._attachment: ListenerAttachment | None = None
        self._next_due: dict[str, float] = {}
        self._notifier = notifier
        self._rng = random.Random(seed)
        self._clock = clock
        self._endpoints = endpoints if endpoints is not None else EndpointTable.shipped()
        self.firmware_version = tuple(firmware_version)
        self.hardware_version = tuple(hardware_version)
        self.serial_number = (0x3A5D00000000 | node_id) if serial_number is None \
            else int(serial_number)
        # configuration (the values the SDO endpoints read and write)
        self.torque_constant_nm_a = float(torque_constant_nm_a)
        self._torque_limit = float(torque_limit_nm)
        self._current_limit = float(current_limit_a)
        self._current_hard_max = max(float(current_limit_a) * 1.5, float(current_limit_a))
        self._vel_limit = float(velocity_limit_rev_s)
        self.torque_mode_vel_limit = bool(torque_mode_vel_limit)
        self.vel_gain = float(vel_gain_nm_per_rev_s)
        self.vel_integrator_gain = 0.0
        self.pos_gain = float(pos_gain_rev_s_per_rev)
        self.inertia = 0.0
        self.traj = {"vel_limit": 2.0, "accel_limit": 0.5, "decel_limit": 0.5}
        self.calibration_time_s = float(calibration_time_s)
        self._watchdog_enabled = bool(watchdog_enabled)
        self._watchdog_timeout = float(watchdog_timeout_s)
        self._can_bitrate = int(can_bitrate)
        self._undervoltage_trip = float(undervoltage_trip_v)
        self._overvoltage_trip = 56.0
        self._fet_limits = [float(fet_temp_limits_c[0]), float(fet_temp_limits_c[1])]
        self._motor_limits = [float(motor_temp_limits_c[0]), float(motor_temp_limits_c[1])]
        self.ambient_c = float(ambient_c)
        self.phase_resistance_ohm = float(phase_resistance_ohm)
        self.fet_resistance_ohm = float(fet_resistance_ohm)
        self._thermal = {
            "motor": (float(motor_thermal_resistance_k_w), float(motor_thermal_time_constant_s)),
            "fet": (float(fet_thermal_resistance_k_w), float(fet_thermal_time_constant_s)),
        }
        # drive state
        self._state = AxisState.IDLE
        self._result = ProcedureResult.SUCCESS
        self._control_mode = ControlMode(control_mode)
        self._input_mode = InputMode(input_mode)
        self._active = ODriveError.NONE
        self._disarm_reason = ODriveError.NONE
        self._persistent = ODriveError.NONE
        self._input_torque = 0.0
        self._input_vel = 0.0
        self._input_pos = 0.0
        self._torque_ff = 0.0
        self._calibrated = bool(calibrated)
        self._busy_until: float | None = None
        self._identify = False
        self._last_feed: float | None = None
        self._watchdog_expired_at: float | None = None
        self._pos = 0.0
        self._pos_offset = 0.0
        self._vel = 0.0
        self._bus_voltage = float(bus_voltage_v)
        self._fet_temp = self.ambient_c
        self._motor_temp = self.ambient_c
        self._thermal_at: float | None = None
        self._in_dfu = False
        self._reboots = 0
        self._saves = 0
        # fault injection
        self._silent = False
        self._drop_fraction = 0.0
        self._delay = 0.0
        self._delayed: collections.deque[tuple[float, can.Message]] = collections.deque()
        self._sdo_fault: str | None = None
        # counters
        self._rx = 0
        self._rx_malformed = 0
        self._rx_refused = 0
        self._tx = 0
        self._tx_dropped = 0
        self._tx_errors = 0
        self._sdo_reads = 0
        self._sdo_writes = 0
        self._sdo_refused = 0
        self._params = self._bindings()
        # the construction arguments are the saved configuration
        self._factory = self._config_values()
        self._saved = dict(self._factory)

    # -- parameters (SDO endpoints) ----------------------------------------
    def _bindings(self) -> dict[str, tuple[Callable[[], Any], Callable[[Any], None] | None]]:
        """endpoint path -> (read, write or None for read-only)."""

        def attr(name: str, conv: Callable[[Any], Any]) -> tuple[Callable[[], Any],
                                                                 Callable[[Any], None]]:
            return (lambda: getattr(self, name)), (lambda v: setattr(self, name, conv(v)))

        def rate(kind: str) -> tuple[Callable[[], Any], Callable[[Any], None]]:
            return (lambda: int(round(self._periods[kind] * 1000.0))), \
                (lambda v: self._set_period_locked(kind, int(v) / 1000.0))

        def limit(store: list[float], i: int) -> tuple[Callable[[], Any], Callable[[Any], None]]:
            return (lambda: store[i]), (lambda v: store.__setitem__(i, float(v)))

        def traj(key: str) -> tuple[Callable[[], Any], Callable[[Any], None]]:
            return (lambda: self.traj[key]), (lambda v: self.traj.__setitem__(key, float(v)))

        b: dict[str, tuple[Callable[[], Any], Callable[[Any], None] | None]] = {
            "vbus_voltage": (lambda: self._bus_voltage, None),
            "ibus": (lambda: self._powers_locked()[2], None),
            "fw_version_major": (lambda: self.firmware_version[0], None),
            "fw_version_minor": (lambda: self.firmware_version[1], None),
            "fw_version_revision": (lambda: self.firmware_version[2], None),
            "can.config.baud_rate": attr("_can_bitrate", int),
            "config.dc_bus_undervoltage_trip_level": attr("_undervoltage_trip", float),
            "config.dc_bus_overvoltage_trip_level": attr("_overvoltage_trip", float),
            "config.inverter0.temp_limit_lower": limit(self._fet_limits, 0),
            "config.inverter0.temp_limit_upper": limit(self._fet_limits, 1),
            "axis0.active_errors": (lambda: int(self._active), None),
            "axis0.disarm_reason": (lambda: int(self._disarm_reason), None),
            "axis0.current_state": (lambda: int(self._state), None),
            "axis0.config.watchdog_timeout": attr("_watchdog_timeout", float),
            "axis0.config.enable_watchdog": (lambda: self._watchdog_enabled,
                                             self._set_watchdog_enabled_locked),
            "axis0.config.can.node_id": (lambda: self.node_id, self._set_node_locked),
            "axis0.config.motor.torque_constant": attr("torque_constant_nm_a", float),
            "axis0.config.motor.current_soft_max": attr("_current_limit", float),
            "axis0.config.motor.current_hard_max": attr("_current_hard_max", float),
            "axis0.motor.foc.Iq_measured": (lambda: self._iq_locked(), None),
            "axis0.motor.fet_thermistor.temperature": (lambda: self._fet_temp, None),
            "axis0.motor.motor_thermistor.temperature": (lambda: self._motor_temp, None),
            "axis0.motor.motor_thermistor.config.temp_limit_lower": limit(self._motor_limits, 0),
            "axis0.motor.motor_thermistor.config.temp_limit_upper": limit(self._motor_limits, 1),
            "axis0.controller.config.enable_torque_mode_vel_limit":
                attr("torque_mode_vel_limit", bool),
            "axis0.controller.config.control_mode": (lambda: int(self._control_mode),
                                                     self._set_control_mode_locked),
            "axis0.controller.config.input_mode": (lambda: int(self._input_mode),
                                                   self._set_input_mode_locked),
            "axis0.controller.config.pos_gain": attr("pos_gain", float),
            "axis0.controller.config.vel_gain": attr("vel_gain", float),
            "axis0.controller.config.vel_integrator_gain": attr("vel_integrator_gain", float),
            "axis0.controller.config.vel_limit": attr("_vel_limit", float),
            "axis0.controller.config.inertia": attr("inertia", float),
            "axis0.trap_traj.config.vel_limit": traj("vel_limit"),
            "axis0.trap_traj.config.accel_limit": traj("accel_limit"),
            "axis0.trap_traj.config.decel_limit": traj("decel_limit"),
        }
        for kind, path in _RATE_ENDPOINTS.items():
            b[path] = rate(kind)
        return b

    def _config_values(self) -> dict[str, Any]:
        """The writable parameters (the saved configuration's content)."""
        return {path: get() for path, (get, put) in self._params.items() if put is not None}

    def _restore_config_locked(self, values: dict[str, Any]) -> None:
        for path, value in values.items():
            put = self._params[path][1]
            assert put is not None
            put(value)

    def _set_period_locked(self, kind: str, period_s: float) -> None:
        if not (math.isfinite(period_s) and period_s >= 0):
            raise ValueError(f"{kind} period must be >= 0 s, got {period_s!r}")
        self._periods[kind] = period_s
        if period_s > 0 and kind not in self._next_due and \
                (self._thread is not None or self._attachment is not None):
            self._next_due[kind] = self._clock()
        elif period_s == 0:
            self._next_due.pop(kind, None)
        self._wake.set()

    def _set_watchdog_enabled_locked(self, value: Any) -> None:
        self._watchdog_enabled = bool(value)
        self._last_feed = self._clock()

    def _set_node_locked(self, value: Any) -> None:
        _check_node(int(value))
        self.node_id = int(value)

    def _set_control_mode_locked(self, value: Any) -> None:
        self._control_mode = ControlMode(int(value))

    def _set_input_mode_locked(self, value: Any) -> None:
        self._input_mode = InputMode(int(value))

    def param(self, path: str) -> Any:
        """The present value of an endpoint (as the drive would answer over SDO)."""
        with self._lock:
            try:
                return self._params[path][0]()
            except KeyError:
                raise KeyError(f"virtual ODrive has no endpoint {path!r}") from None

    def set_param(self, path: str, value: Any) -> None:
        """Set an endpoint as odrivetool would (misconfigure on purpose); not
        saved until :meth:`save_configuration`. Unknown or read-only: KeyError."""
        with self._lock:
            binding = self._params.get(path)
            if binding is None or binding[1] is None:
                raise KeyError(f"virtual ODrive has no writable endpoint {path!r}")
            binding[1](value)
        self._wake.set()

    def save_configuration(self) -> None:
        """Save the present parameters (what SAVE_CONFIGURATION does, without
        the reboot)."""
        with self._lock:
            self._saved = self._config_values()
            self._saves += 1

    def reboot(self) -> None:
        """Reboot: saved configuration back, errors cleared, axis IDLE."""
        with self._lock:
            self._reboot_locked()

    def _reboot_locked(self) -> None:
        self._restore_config_locked(self._saved)
        self._state = AxisState.IDLE
        self._result = ProcedureResult.SUCCESS
        self._busy_until = None
        self._active = ODriveError(int(self._persistent))
        self._disarm_reason = ODriveError.NONE
        self._watchdog_expired_at = None
        self._input_torque = self._input_vel = self._torque_ff = 0.0
        self._input_pos = 0.0
        self._pos_offset = 0.0
        self._last_feed = None
        self._reboots += 1

    def leave_dfu(self) -> None:
        """Back from DFU mode (as after flashing): rebooted, talking again."""
        with self._lock:
            self._in_dfu = False
            self._reboot_locked()

    @property
    def endpoints(self) -> EndpointTable:
        return self._endpoints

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

    def set_temperatures(self, fet_c: float | None = None, motor_c: float | None = None) -> None:
        """Force the FET and/or motor temperature [deg C] (they then evolve
        from there under the thermal model)."""
        with self._lock:
            if fet_c is not None:
                self._fet_temp = float(fet_c)
            if motor_c is not None:
                self._motor_temp = float(motor_c)

    def torque_limit(self) -> float:
        """Effective torque limit [N m]: min(torque_limit, current_limit * Kt),
        derated by temperature."""
        with self._lock:
            return self._torque_limit_locked()

    def _derate_locked(self) -> float:
        factor = 1.0
        for temp, (lo, hi) in ((self._fet_temp, self._fet_limits),
                               (self._motor_temp, self._motor_limits)):
            if temp > lo and hi > lo:
                factor = min(factor, max(0.0, (hi - temp) / (hi - lo)))
        return factor

    def _torque_limit_locked(self) -> float:
        return min(self._torque_limit, self._current_limit * self.torque_constant_nm_a) * \
            self._derate_locked()

    def torque_command(self) -> float:
        """Motor-side torque [N m] the power stage applies now."""
        with self._lock:
            return self._torque_command_locked()

    def _torque_command_locked(self) -> float:
        if self._state != AxisState.CLOSED_LOOP_CONTROL:
            return 0.0
        limit = self._torque_limit_locked()
        vel = self._vel if math.isfinite(self._vel) else 0.0
        if self._control_mode == ControlMode.TORQUE:
            torque = self._input_torque
            if self.torque_mode_vel_limit and math.isfinite(self._vel_limit):
                lo = (-self._vel_limit - vel) * self.vel_gain
                hi = (self._vel_limit - vel) * self.vel_gain
                torque = min(max(torque, lo), hi)
        elif self._control_mode in (ControlMode.VELOCITY, ControlMode.POSITION):
            if self._control_mode == ControlMode.POSITION:
                pos = self._pos + self._pos_offset if math.isfinite(self._pos) else 0.0
                target = self.pos_gain * (self._input_pos - pos) + self._input_vel
            else:
                target = self._input_vel
            if math.isfinite(self._vel_limit):
                target = min(max(target, -self._vel_limit), self._vel_limit)
            torque = self.vel_gain * (target - vel) + self._torque_ff
        else:
            return 0.0
        return min(max(torque, -limit), limit)

    def _iq_locked(self) -> float:
        kt = self.torque_constant_nm_a
        return self._torque_command_locked() / kt if kt > 0 else 0.0

    def _powers_locked(self) -> tuple[float, float, float]:
        """(electrical W, mechanical W, bus current A)."""
        torque = self._torque_command_locked()
        mech = torque * _finite(self._vel) * 2.0 * math.pi
        iq = self._iq_locked()
        loss = 1.5 * iq * iq * (self.phase_resistance_ohm + self.fet_resistance_ohm)
        elec = mech + loss
        current = elec / self._bus_voltage if self._bus_voltage > 0 else 0.0
        return elec, mech, current

    def _heat_locked(self, now: float) -> None:
        """Advance the two first-order thermal models to ``now``, in steps of
        at least THERMAL_STEP_S (time constants are tens of seconds: the
        exact solution over 10 ms with the present Iq is as good as per tick,
        and the tick stays cheap)."""
        last = self._thermal_at
        if last is None:
            self._thermal_at = now
            return
        dt = now - last
        if dt < THERMAL_STEP_S:
            return
        self._thermal_at = now
        iq = self._iq_locked()
        for name, resistance_ohm in (("motor", self.phase_resistance_ohm),
                                     ("fet", self.fet_resistance_ohm)):
            r_th, tau = self._thermal[name]
            steady = self.ambient_c + 1.5 * iq * iq * resistance_ohm * r_th
            temp = self._motor_temp if name == "motor" else self._fet_temp
            temp += (steady - temp) * (1.0 - math.exp(-dt / tau)) if tau > 0 else steady - temp
            if name == "motor":
                self._motor_temp = temp
            else:
                self._fet_temp = temp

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
                torque_limit_nm=self._torque_limit_locked(),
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
                input_pos_rev=self._input_pos,
                fet_temperature_c=self._fet_temp,
                motor_temperature_c=self._motor_temp,
                bus_voltage_v=self._bus_voltage,
                reboots=self._reboots,
                saves=self._saves,
                in_dfu=self._in_dfu,
                sdo_reads=self._sdo_reads,
                sdo_writes=self._sdo_writes,
                sdo_refused=self._sdo_refused,
                rx_refused=self._rx_refused,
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

    def set_sdo_fault(self, fault: str | None) -> None:
        """Answer SDO reads badly: "silent" (no answer), "wrong_endpoint"
        (the answer names another endpoint id), "bad_value" (bits no value of
        the endpoint's type has), "short" (a 5-byte TxSdo); None: correctly."""
        if fault is not None and fault not in SDO_FAULTS:
            raise ValueError(f"unknown SDO fault {fault!r} (one of {SDO_FAULTS} or None)")
        with self._lock:
            self._sdo_fault = fault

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
        self._transmit_raw(arb_id, data)

    def _transmit_raw(self, arb_id: int, data: bytes) -> None:
        msg = can.Message(arbitration_id=arb_id, data=data, is_extended_id=False)
        with self._lock:
            if self._in_dfu or self._silent or (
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
            n = self.node_id
            if kind == "heartbeat":
                return Heartbeat(n, self._active, self._state, self._result, False)
            if kind == "encoder":
                return EncoderEstimates(n, _finite(self._pos + self._pos_offset),
                                        _finite(self._vel))
            if kind == "error":
                return GetError(n, self._active, self._disarm_reason)
            if kind == "version":
                hw, fw = self.hardware_version, self.firmware_version
                return Version(n, 2, hw[0], hw[1], hw[2], fw[0], fw[1], fw[2], 0)
            if kind == "address":
                return Address(n, n, self.serial_number)
            if kind == "temperature":
                return Temperature(n, _finite(self._fet_temp), _finite(self._motor_temp))
            torque = self._torque_command_locked()
            if kind == "torques":
                target = self._input_torque if self._control_mode == ControlMode.TORQUE else torque
                return Torques(n, target, torque)
            if kind == "iq":
                iq = self._iq_locked()
                return Iq(n, _finite(iq), _finite(iq))
            elec, mech, current = self._powers_locked()
            if kind == "bus":
                return BusVoltageCurrent(n, _finite(self._bus_voltage), _finite(current))
            if kind == "powers":
                return Powers(n, _finite(elec), _finite(mech))
        raise ValueError(kind)

    # -- reception ---------------------------------------------------------
    def _on_message(self, msg: can.Message) -> None:
        # Notifier thread; never raises.
        try:
            if msg.is_error_frame or msg.is_extended_id:
                return
            node = msg.arbitration_id >> 5
            if node != self.node_id and node != BROADCAST_NODE_ID:
                return
            try:
                frame = decode(msg.arbitration_id, msg.data, msg.is_remote_frame)
            except FrameError as exc:
                with self._lock:
                    self._rx_malformed += 1
                log.debug("virtual ODrive %d: ignored frame: %s", self.node_id, exc)
                return
            if node == BROADCAST_NODE_ID and not (
                    isinstance(frame, RemoteRequest) and frame.cmd_id == Address.CMD_ID):
                return  # only discovery is broadcast here
            with self._lock:
                if self._in_dfu:
                    return  # the bootloader does not speak CAN Simple
                self._rx += 1
            self._handle(frame, self._clock())
        except Exception:  # pragma: no cover - keep the Notifier alive
            log.exception("virtual ODrive %d: error handling frame", self.node_id)

    def _handle(self, frame: _Frame | RemoteRequest, now: float) -> None:
        if isinstance(frame, RemoteRequest):
            kind = _RTR_KINDS.get(frame.cmd_id)
            if kind is not None:
                self._transmit(self._frame(kind))
            return
        if isinstance(frame, RxSdo):
            self._handle_sdo(frame, now)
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
            elif isinstance(frame, SetInputPos):
                if self._input_mode != InputMode.INACTIVE:
                    self._input_pos = frame.input_pos_rev
                    self._input_vel = frame.vel_ff_rev_s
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
            elif isinstance(frame, SetTrajVelLimit):
                self.traj["vel_limit"] = frame.traj_vel_limit_rev_s
            elif isinstance(frame, SetTrajAccelLimits):
                self.traj["accel_limit"] = frame.traj_accel_limit_rev_s2
                self.traj["decel_limit"] = frame.traj_decel_limit_rev_s2
            elif isinstance(frame, SetTrajInertia):
                self.inertia = frame.traj_inertia_nm_per_rev_s2
            elif isinstance(frame, SetPosGain):
                self.pos_gain = frame.pos_gain_rev_s_per_rev
            elif isinstance(frame, SetVelGains):
                self.vel_gain = frame.vel_gain_nm_per_rev_s
                self.vel_integrator_gain = frame.vel_integrator_gain_nm_per_rev
            elif isinstance(frame, SetAbsolutePosition):
                self._pos_offset = frame.position_rev - _finite(self._pos)
            elif isinstance(frame, Estop):
                self._raise_locked(ODriveError.ESTOP_REQUESTED)
            elif isinstance(frame, ClearErrors):
                self._clear_errors_locked(bool(frame.identify))
            elif isinstance(frame, Reboot):
                self._reboot_action_locked(frame.action)
            elif isinstance(frame, EnterDfuMode):
                self._reboot_action_locked(RebootAction.ENTER_DFU_MODE)
            elif isinstance(frame, Address):
                if frame.serial_number in (0, self.serial_number):
                    try:
                        self._set_node_locked(frame.address_node_id)
                    except Exception:
                        self._rx_refused += 1
            # Frames a drive sends (another node with our id) are ignored.
        self._wake.set()

    def _clear_errors_locked(self, identify: bool) -> None:
        self._active = ODriveError(int(self._persistent))
        self._disarm_reason = ODriveError.NONE
        self._watchdog_expired_at = None
        self._identify = identify
        if self._result == ProcedureResult.DISARMED and not self._active:
            self._result = ProcedureResult.SUCCESS

    def _reboot_action_locked(self, action: RebootAction | int) -> None:
        if self._state != AxisState.IDLE or action not in set(RebootAction):
            self._rx_refused += 1  # the firmware acts on these only while idle
            return
        if action == RebootAction.SAVE_CONFIGURATION:
            self._saved = self._config_values()
            self._saves += 1
        elif action == RebootAction.ERASE_CONFIGURATION:
            self._saved = dict(self._factory)
        elif action == RebootAction.ENTER_DFU_MODE:
            self._in_dfu = True
            return
        self._reboot_locked()

    # -- SDO ----------------------------------------------------------------
    def _handle_sdo(self, frame: RxSdo, now: float) -> None:
        endpoint = self._endpoints.by_id(frame.endpoint_id)
        with self._lock:
            binding = self._params.get(endpoint.path) if endpoint is not None else None
            if endpoint is None or not (binding is not None or endpoint.is_function):
                self._sdo_refused += 1
                return
            if frame.opcode == SdoOpcode.READ:
                if binding is None:
                    self._sdo_refused += 1  # a function has no value
                    return
                self._sdo_reads += 1
                try:
                    raw = endpoint.encode(_typed(endpoint, binding[0]()))
                except EndpointError:
                    self._sdo_refused += 1
                    return
                fault = self._sdo_fault
            elif frame.opcode == SdoOpcode.WRITE:
                if endpoint.is_function:
                    self._sdo_writes += 1
                    self._call_locked(endpoint.path, now)
                    return
                if binding[1] is None:  # type: ignore[index]
                    self._sdo_refused += 1
                    return
                try:
                    value = endpoint.decode(frame.value)
                    binding[1](value)  # type: ignore[index, misc]
                except (EndpointError, ValueError, TypeError):
                    self._sdo_refused += 1
                    return
                self._sdo_writes += 1
                self._wake.set()
                return
            else:
                self._sdo_refused += 1
                return
        if fault == "silent":
            return
        eid = frame.endpoint_id
        if fault == "wrong_endpoint":
            eid = (eid + 1) & 0xFFFF
        elif fault == "bad_value":
            raw = 0xFFFFFFFF if endpoint.type != "float" else 0x7FC00000 | 0xFF000000
            if endpoint.type == "uint32" or endpoint.type == "int32":
                raw = 0  # every u32 is a value: answer the wrong one
        arb_id, data = TxSdo(self.node_id, 0, eid, 0, raw).encode()
        if fault == "short":
            data = data[:5]
        self._transmit_raw(arb_id, data)

    def _call_locked(self, path: str, now: float) -> None:
        if path == "save_configuration":
            self._reboot_action_locked(RebootAction.SAVE_CONFIGURATION)
        elif path == "erase_configuration":
            self._reboot_action_locked(RebootAction.ERASE_CONFIGURATION)
        elif path == "reboot":
            self._reboot_action_locked(RebootAction.REBOOT)
        elif path == "clear_errors":
            self._clear_errors_locked(False)
        elif path == "axis0.watchdog_feed":
            self._last_feed = now
        else:
            self._sdo_refused += 1

    # -- state machine --------------------------------------------------------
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

    def _protect_locked(self) -> None:
        """The firmware's protections: bus undervoltage and over-temperature."""
        if self._state != AxisState.CLOSED_LOOP_CONTROL:
            return
        if self._bus_voltage < self._undervoltage_trip:
            self._raise_locked(ODriveError.DC_BUS_UNDER_VOLTAGE)
        if self._fet_temp > self._fet_limits[1]:
            self._raise_locked(ODriveError.INVERTER_OVER_TEMP)
        if self._motor_temp > self._motor_limits[1]:
            self._raise_locked(ODriveError.MOTOR_OVER_TEMP)

    def tick(self, now: float) -> float:
        """The firmware's timing duties at ``now`` [s on the drive's clock]:
        watchdog, protections, thermal model, calibration, delayed frames,
        cyclic messages. Returns the instant the next duty falls due."""
        wake_at = now + 0.05
        due_msgs: list[can.Message] = []
        with self._lock:
            self._heat_locked(now)
            self._protect_locked()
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
                if period <= 0:
                    next_due.pop(kind, None)
                    continue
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


def _typed(endpoint: Endpoint, value: Any) -> Any:
    """A stored value in the endpoint's type (floats clamped finite)."""
    if endpoint.type == "float":
        return float(value) if math.isfinite(float(value)) else _finite(float(value))
    if endpoint.type == "bool":
        return bool(value)
    return int(value)


__all__ = ["BAD_FRAME_KINDS", "BROADCAST_NODE_ID", "SDO_FAULTS", "VirtualODrive",
           "VirtualODriveState"]
