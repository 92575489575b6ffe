"""Host-side client for one ODrive axis over CAN Simple (firmware 0.6).

``ODriveAxis`` sends commands as single frames (never waits for a reply) and
receives in the background through a python-can :class:`can.Notifier`.
Every received frame for its node is decoded with the strict codec; frames
that fail decoding are counted, never raised in the receive thread.

Units and sides
---------------
* ``gear_ratio`` = motor revolutions per wheel revolution (>= 1 for a
  reduction). The ODrive reports motor-side position [rev] and velocity
  [rev/s] and takes motor-side torque [N m].
* ``set_motor_torque(t)`` sends ``t`` unchanged (motor side).
* ``set_wheel_torque(t)`` sends ``direction * t / gear_ratio`` (ideal,
  lossless gearbox: wheel torque = motor torque * gear ratio).
* Wheel angle [rad] = ``direction * 2 pi * pos_rev / gear_ratio``; wheel speed
  likewise from ``vel_rev_s``; rim speed [m/s] = wheel speed * wheel radius.
* ``direction`` (+1/-1) flips a mirrored motor (the left wheel of a
  differential drive usually) so that positive means forward for both.

Watchdog
--------
The ODrive watchdog is enabled and timed in the drive's configuration
(``axis0.config.enable_watchdog``, ``watchdog_timeout``), not over CAN Simple.
The drive feeds it on every received ``Set_Input_*`` frame. This client keeps
the time it last sent one (``since_last_input()``) and ``feed_watchdog()``
re-sends the last input command. It deliberately has no keep-alive thread: if
the control loop stops, the drive's watchdog must fire.

The whole CAN Simple 0.6 set
----------------------------
Every host-to-drive message has a typed method (``set_input_pos``,
``set_traj_vel_limit``, ``set_traj_accel_limits``, ``set_traj_inertia``,
``set_pos_gain``, ``set_vel_gains``, ``set_absolute_position``, ``reboot``,
``save_configuration``, ``set_node_id``, ...) and every Get_* message an RTR
request (``request_version``, ``request_iq``, ``request_temperature``,
``request_powers``, ...) whose answer lands in the snapshot like the cyclic
frames. Enter_DFU_Mode is encodable in the codec but deliberately has no
method here: the daemon never sends it.

Parameters go over RxSdo/TxSdo by endpoint id: ``sdo_read_request(endpoint)``
sends the READ, the answer is kept per endpoint id (``sdo_answer(id)``);
``sdo_write(endpoint, value)`` and ``sdo_call(endpoint)`` send a WRITE. The
waiting (and the version check) is :mod:`firmware_io.odrive.sdo`'s.

Several axes on one bus share one Notifier: pass ``notifier=`` explicitly, or
let the client find the Notifier already attached to ``bus`` (python-can
refuses two Notifiers on one bus). A :class:`firmware_io.poller.BusPoller`
passed as ``notifier`` receives instead, in the thread that polls it (the
daemon's control loop).
"""

from __future__ import annotations

import logging
import math
import threading
import time
import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import can

from firmware_io.bus import ListenerAttachment, to_can_message
from firmware_io.clock import Clock
from firmware_io.drivers import DriverState, DriveStatus, WheelDriver
from firmware_io.errors import FrameError, UnknownCommandError
from firmware_io.odrive.codec import (
    _F32_MAX,
    Address,
    AxisState,
    BusVoltageCurrent,
    ClearErrors,
    ControlMode,
    EncoderEstimates,
    Estop,
    GetError,
    Heartbeat,
    InputMode,
    Iq,
    ODriveError,
    Powers,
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
    error_names,
)
from firmware_io.odrive.endpoints import Endpoint
from firmware_io.poller import BusPoller

log = logging.getLogger("firmware_io.odrive")

KINDS: tuple[str, ...] = ("heartbeat", "encoder", "error", "bus", "torques", "version",
                          "iq", "temperature", "powers", "address")
_KIND_OF: dict[type, str] = {
    Heartbeat: "heartbeat",
    EncoderEstimates: "encoder",
    GetError: "error",
    BusVoltageCurrent: "bus",
    Torques: "torques",
    Version: "version",
    Iq: "iq",
    Temperature: "temperature",
    Powers: "powers",
    Address: "address",
}
_TYPE_OF: dict[str, type[_Frame]] = {v: k for k, v in _KIND_OF.items()}
_TWO_PI = 2.0 * math.pi
_TORQUE_STRUCT = SetInputTorque.struct()
# OdriveLink.read's columns by name, filled when a link is first attached
# (the compiled core is imported only then).
_LINK_COL: dict[str, int] = {}
# The kinds a link keeps (the rest are decoded here either way).
_LINK_KINDS = frozenset(("heartbeat", "encoder", "error", "torques"))
# _last_input value meaning "Set_Input_Torque with _last_motor_torque" (the
# frame object is built only when feed_watchdog() needs it).
_TORQUE_INPUT = object()


class DriveSendError(RuntimeError):
    """A frame could not be handed to the CAN interface (one-line message)."""


@dataclass(frozen=True)
class ODriveSnapshot:
    """Latest ODrive messages with their monotonic receive times (None = never)."""

    node_id: int
    stamp: float
    heartbeat: Heartbeat | None
    encoder: EncoderEstimates | None
    error: GetError | None
    bus: BusVoltageCurrent | None
    torques: Torques | None
    received_at: Mapping[str, float | None]
    last_input_at: float | None
    last_motor_torque_nm: float
    frames_received: int
    malformed_frames: int
    unknown_frames: int
    error_frames: int
    send_errors: int
    last_malformed: str
    version: Version | None = None
    iq: Iq | None = None
    temperature: Temperature | None = None
    powers: Powers | None = None
    sdo_answers: int = 0

    def age(self, kind: str) -> float:
        at = self.received_at[_check_kind(kind)]
        return math.inf if at is None else max(0.0, self.stamp - at)


def _check_kind(kind: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"unknown feedback kind {kind!r} (one of {', '.join(KINDS)})")
    return kind


class _AxisListener(can.Listener):
    def __init__(self, axis: ODriveAxis) -> None:
        self._axis = weakref.ref(axis)

    def on_message_received(self, msg: can.Message) -> None:
        axis = self._axis()
        if axis is not None:
            axis._on_message(msg)

    def frame_route(self) -> tuple[int, Callable[[int, bytes, bool], None]]:
        """For firmware_io.poller: this node's classic frames, without a
        can.Message, straight to the axis (the poller holds the axis until
        close() detaches it; a Notifier holds only this weak listener)."""
        axis = self._axis()
        if axis is None:
            return -1, lambda arbitration_id, data, is_remote: None
        return axis.node_id, axis._on_frame

    def on_error(self, exc: Exception) -> None:
        axis = self._axis()
        if axis is not None:
            axis._on_bus_error(exc)

    def stop(self) -> None:
        pass


class ODriveAxis(WheelDriver):
    """One ODrive axis (CAN node) as a :class:`WheelDriver`."""

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int,
        gear_ratio: float = 1.0,
        wheel_radius_m: float = 0.0625,
        *,
        direction: int = 1,
        notifier: can.Notifier | BusPoller | None = None,
        send_timeout_s: float = 0.002,
        clock: Clock = time.monotonic,
    ) -> None:
        _check_node(node_id)
        if not (math.isfinite(gear_ratio) and gear_ratio > 0):
            raise ValueError(f"gear_ratio must be finite and > 0, got {gear_ratio!r}")
        if not (math.isfinite(wheel_radius_m) and wheel_radius_m > 0):
            raise ValueError(f"wheel_radius_m must be finite and > 0, got {wheel_radius_m!r}")
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction!r}")
        self.bus = bus
        self.node_id = node_id
        self.gear_ratio = float(gear_ratio)
        self.wheel_radius_m = float(wheel_radius_m)
        self.direction = direction
        self._send_timeout_s = send_timeout_s
        self._clock = clock
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._latest: dict[str, _Frame | None] = {k: None for k in KINDS}
        self._received_at: dict[str, float | None] = {k: None for k in KINDS}
        self._last_input: _Frame | object | None = None
        self._last_input_at: float | None = None
        self._last_motor_torque = 0.0
        self._arm_requested_at: float | None = None
        self._frames = 0
        self._malformed = 0
        self._unknown = 0
        self._error_frames = 0
        self._send_errors = 0
        self._last_malformed = ""
        self._waiters = 0  # threads in wait_for(): notify only when someone waits
        # endpoint id -> (raw 32-bit value, receive time, sequence number) of
        # the latest TxSdo; the sequence (TxSdo frames received so far) tells
        # an answer to this request from an older one at the same instant.
        self._sdo: dict[int, tuple[int, float, int]] = {}
        self._sdo_answers = 0
        self._torque_arb_id = (node_id << 5) | SetInputTorque.CMD_ID
        # A bus that sends a data frame without a can.Message (firmware_io.bus
        # udp_multicast): the torque frame goes out every control cycle.
        make_sender = getattr(bus, "data_frame_sender", None)
        self._torque_sender: Callable[[bytes], None] | None = (
            make_sender(self._torque_arb_id, _TORQUE_STRUCT.size, send_timeout_s)
            if make_sender is not None else None)
        # slipd_core.OdriveLink holding this axis's cyclic feedback (heartbeat,
        # encoder estimates, Get_Error, Get_Torques) and its wheel index; None:
        # every frame is decoded here.
        self._link: Any | None = None
        self._link_wheel = 0
        self._link_buf: Any | None = None
        self._listener = _AxisListener(self)
        self._attachment = ListenerAttachment(bus, self._listener, notifier)

    def close(self) -> None:
        """Detach from the bus. The drive keeps its state (call disarm() first)."""
        self._attachment.detach()

    # -- the core's drive link -------------------------------------------------
    def attach_link(self, link: Any, wheel: int) -> None:
        """Take the cyclic feedback from ``link`` (slipd_core.OdriveLink,
        wheel 0 left / 1 right) from now on: the frames it keeps never reach
        this object, which reads them from the link when asked."""
        import numpy as np

        from slipd_core import FEEDBACK_COLUMNS

        if not _LINK_COL:
            _LINK_COL.update({name: i for i, name in enumerate(FEEDBACK_COLUMNS)})
        if link.nodes[wheel] != self.node_id:
            raise ValueError(f"link wheel {wheel} is node {link.nodes[wheel]}, not {self.node_id}")
        with self._lock:
            self._link, self._link_wheel = link, wheel
            self._link_buf = np.zeros((2, len(FEEDBACK_COLUMNS)))

    def detach_link(self) -> None:
        """Back to decoding every frame here (the link's last feedback kept)."""
        with self._lock:
            self._sync_link_locked()
            self._link = None

    def _sync_link_locked(self) -> None:
        # The link's latest cyclic frames as this object's frames (built only
        # when one is newer than what is held). Called with self._lock held.
        link = self._link
        if link is None:
            return
        buf = self._link_buf
        link.read(self._clock(), buf)
        r = buf[self._link_wheel].tolist()
        at = self._received_at
        c = _LINK_COL
        n = self.node_id
        hb_at, enc_at, err_at, tq_at = (None if math.isnan(r[c[k]]) else r[c[k]]
                                        for k in ("hb_at_s", "enc_at_s", "err_at_s",
                                                  "torques_at_s"))
        if hb_at is not None and hb_at != at["heartbeat"]:
            self._latest["heartbeat"] = Heartbeat(
                n, ODriveError(int(r[c["axis_error"]])), int(r[c["axis_state"]]),
                int(r[c["procedure_result"]]), bool(r[c["trajectory_done"]]))
            at["heartbeat"] = hb_at
        if enc_at is not None and enc_at != at["encoder"]:
            self._latest["encoder"] = EncoderEstimates(n, r[c["pos_rev"]], r[c["vel_rev_s"]])
            at["encoder"] = enc_at
        if err_at is not None and err_at != at["error"]:
            self._latest["error"] = GetError(n, ODriveError(int(r[c["active_errors"]])),
                                             ODriveError(int(r[c["disarm_reason"]])))
            at["error"] = err_at
        if tq_at is not None and tq_at != at["torques"]:
            self._latest["torques"] = Torques(n, r[c["torque_target_motor_nm"]],
                                              r[c["torque_estimate_motor_nm"]])
            at["torques"] = tq_at

    # -- receive -----------------------------------------------------------
    def _on_message(self, msg: can.Message) -> None:
        # Runs in the Notifier thread: must never raise.
        try:
            if msg.is_error_frame:
                with self._lock:
                    self._error_frames += 1
                return
            if msg.is_extended_id or (msg.arbitration_id >> 5) != self.node_id:
                return
            self._on_frame(msg.arbitration_id, msg.data, msg.is_remote_frame)
        except Exception:  # pragma: no cover - defensive: keep the Notifier alive
            log.exception("node %d: unexpected error handling a frame", self.node_id)

    def _on_frame(self, arbitration_id: int, data: bytes | bytearray, is_remote: bool) -> None:
        """A classic 11-bit frame of this node (from _on_message, or routed
        here directly by firmware_io.poller). Must never raise."""
        try:
            now = self._clock()
            link = self._link
            if link is not None and link.consume(arbitration_id, bytes(data), False,
                                                 bool(is_remote), False, now):
                return  # cyclic feedback: the link keeps it
            try:
                frame = decode(arbitration_id, data, is_remote, is_extended_id=False)
            except UnknownCommandError:
                with self._lock:
                    self._unknown += 1
                return
            except FrameError as exc:
                with self._lock:
                    self._malformed += 1
                    self._last_malformed = str(exc)
                log.debug("node %d: malformed frame: %s", self.node_id, exc)
                return
            if type(frame) is TxSdo:
                with self._lock:
                    self._frames += 1
                    self._sdo_answers += 1
                    self._sdo[frame.endpoint_id] = (frame.value, now, self._sdo_answers)
                    if self._waiters:
                        self._cond.notify_all()
                return
            kind = _KIND_OF.get(type(frame))
            if kind is None:
                return  # a command or RTR from another host: not feedback
            with self._lock:
                self._frames += 1
                self._latest[kind] = frame
                self._received_at[kind] = now
                if self._waiters:
                    self._cond.notify_all()
        except Exception:  # pragma: no cover - defensive: keep the Notifier alive
            log.exception("node %d: unexpected error handling a frame", self.node_id)

    def _on_bus_error(self, exc: Exception) -> None:
        with self._lock:
            self._error_frames += 1
        log.warning("node %d: CAN receive error: %s", self.node_id, exc)

    # -- send --------------------------------------------------------------
    def _send(self, frame: _Frame | RemoteRequest) -> None:
        self._send_message(to_can_message(frame), getattr(frame, "NAME", "remote request"))

    def _send_message(self, msg: can.Message, name: str) -> None:
        try:
            self.bus.send(msg, timeout=self._send_timeout_s)
        except can.CanError as exc:
            raise self._send_failed(name, exc) from exc

    def _send_failed(self, name: str, exc: can.CanError) -> DriveSendError:
        with self._lock:
            self._send_errors += 1
        reason = " ".join(str(exc).split())
        return DriveSendError(f"node {self.node_id}: cannot send {name}: {reason}")

    def request_state(self, state: AxisState | int) -> None:
        """Send Set_Axis_State (IDLE or CLOSED_LOOP_CONTROL, or any AxisState)."""
        frame = SetAxisState(self.node_id, state)  # type: ignore[arg-type]
        with self._lock:
            if frame.requested_state == AxisState.CLOSED_LOOP_CONTROL:
                self._arm_requested_at = self._clock()
            else:
                self._arm_requested_at = None
        self._send(frame)

    def set_controller_mode(
        self, control_mode: ControlMode | int, input_mode: InputMode | int = InputMode.PASSTHROUGH
    ) -> None:
        self._send(SetControllerMode(self.node_id, control_mode, input_mode))  # type: ignore[arg-type]

    def set_torque_mode(self) -> None:
        """Torque control, passthrough input."""
        self.set_controller_mode(ControlMode.TORQUE, InputMode.PASSTHROUGH)

    def set_motor_torque(self, torque_nm: float) -> None:
        """Set_Input_Torque with a motor-side torque [N m]; feeds the watchdog.

        Called every control cycle: a finite float in float32 range is packed
        straight into the frame; anything else goes through the codec's
        validation (which raises its usual error for NaN, inf, out of range
        or a non-number)."""
        t = torque_nm
        if type(t) is not float or not -_F32_MAX <= t <= _F32_MAX:  # NaN fails too
            t = SetInputTorque(self.node_id, torque_nm).torque_nm
        self._send_torque_payload(_TORQUE_STRUCT.pack(t), t)

    set_torque = set_motor_torque

    def note_link_torque(self) -> None:
        """The link sent this axis's Set_Input_Torque (firmware_io.odrive.link):
        the watchdog-feed bookkeeping of set_motor_torque(), with the
        motor-side torque the link encoded."""
        link = self._link
        assert link is not None
        t = link.last_motor_torque_nm[self._link_wheel]
        with self._lock:
            self._last_input = _TORQUE_INPUT
            self._last_input_at = self._clock()
            self._last_motor_torque = t

    def send_torque_frame(self, data: bytes) -> None:
        """Send a Set_Input_Torque payload the link encoded (a bus without
        a batch path, or a full socket buffer); feeds the watchdog."""
        self._send_torque_payload(data, _TORQUE_STRUCT.unpack_from(data)[0])

    def _send_torque_payload(self, data: bytes, motor_torque_nm: float) -> None:
        # One send and one watchdog-feed bookkeeping for both torque paths.
        sender = self._torque_sender
        if sender is not None:
            try:
                sender(data)
            except can.CanError as exc:
                raise self._send_failed(SetInputTorque.NAME, exc) from exc
        else:
            self._send_message(
                can.Message(arbitration_id=self._torque_arb_id, is_extended_id=False,
                            data=data),
                SetInputTorque.NAME)
        with self._lock:
            self._last_input = _TORQUE_INPUT
            self._last_input_at = self._clock()
            self._last_motor_torque = motor_torque_nm

    def wheel_to_motor_torque(self, wheel_torque_nm: float) -> float:
        return self.direction * wheel_torque_nm / self.gear_ratio

    def set_wheel_torque(self, torque_nm: float) -> None:
        """Wheel-side torque [N m] -> motor side (divide by gear ratio, apply direction)."""
        self.set_motor_torque(self.direction * torque_nm / self.gear_ratio)

    def set_input_vel(self, vel_rev_s: float, torque_ff_nm: float = 0.0) -> None:
        """Set_Input_Vel (motor side); feeds the watchdog."""
        frame = SetInputVel(self.node_id, vel_rev_s, torque_ff_nm)
        self._send(frame)
        with self._lock:
            self._last_input = frame
            self._last_input_at = self._clock()

    def feed_watchdog(self) -> None:
        """Re-send the last Set_Input_* frame (zero torque if none was sent)."""
        with self._lock:
            frame = self._last_input
            torque = self._last_motor_torque
        if frame is None:
            self.set_motor_torque(0.0)
            return
        if frame is _TORQUE_INPUT:
            frame = SetInputTorque(self.node_id, torque)
        self._send(frame)
        with self._lock:
            self._last_input_at = self._clock()

    def since_last_input(self) -> float:
        """Seconds since a Set_Input_* frame was last sent (inf if never)."""
        with self._lock:
            at = self._last_input_at
        return math.inf if at is None else self._clock() - at

    def set_limits(self, velocity_limit_rev_s: float, current_limit_a: float) -> None:
        """Set_Limits, motor side: velocity [rev/s] and current [A]."""
        self._send(SetLimits(self.node_id, velocity_limit_rev_s, current_limit_a))

    def estop(self) -> None:
        with self._lock:
            self._arm_requested_at = None
        self._send(Estop(self.node_id))

    def clear_errors(self, identify: bool = False) -> None:
        self._send(ClearErrors(self.node_id, int(bool(identify))))

    def set_input_pos(self, pos_rev: float, vel_ff_rev_s: float = 0.0,
                      torque_ff_nm: float = 0.0) -> None:
        """Set_Input_Pos (motor side; feed-forwards in 0.001 steps); feeds the
        watchdog."""
        frame = SetInputPos(self.node_id, pos_rev, vel_ff_rev_s, torque_ff_nm)
        self._send(frame)
        with self._lock:
            self._last_input = frame
            self._last_input_at = self._clock()

    def set_traj_vel_limit(self, vel_limit_rev_s: float) -> None:
        self._send(SetTrajVelLimit(self.node_id, vel_limit_rev_s))

    def set_traj_accel_limits(self, accel_rev_s2: float, decel_rev_s2: float) -> None:
        self._send(SetTrajAccelLimits(self.node_id, accel_rev_s2, decel_rev_s2))

    def set_traj_inertia(self, inertia_nm_per_rev_s2: float) -> None:
        self._send(SetTrajInertia(self.node_id, inertia_nm_per_rev_s2))

    def set_pos_gain(self, gain_rev_s_per_rev: float) -> None:
        self._send(SetPosGain(self.node_id, gain_rev_s_per_rev))

    def set_vel_gains(self, gain_nm_per_rev_s: float, integrator_gain_nm_per_rev: float) -> None:
        self._send(SetVelGains(self.node_id, gain_nm_per_rev_s, integrator_gain_nm_per_rev))

    def set_absolute_position(self, pos_rev: float) -> None:
        """Set_Absolute_Position: the drive reports ``pos_rev`` [rev] from here on."""
        self._send(SetAbsolutePosition(self.node_id, pos_rev))

    def reboot(self, action: RebootAction = RebootAction.REBOOT) -> None:
        """Reboot (or save/erase the configuration, which reboots too). The
        firmware acts on it only while the axis is IDLE. ENTER_DFU_MODE is
        refused here: the daemon never puts a drive into DFU."""
        if int(action) == RebootAction.ENTER_DFU_MODE:
            raise ValueError("slipd never sends a drive into DFU mode")
        self._send(Reboot(self.node_id, action))

    def save_configuration(self) -> None:
        """Reboot with SAVE_CONFIGURATION: the drive saves and reboots."""
        self.reboot(RebootAction.SAVE_CONFIGURATION)

    def set_node_id(self, new_node_id: int, serial_number: int) -> None:
        """Address: the drive with ``serial_number`` takes ``new_node_id``.
        This client keeps talking to its own node id."""
        _check_node(new_node_id)
        self._send(Address(self.node_id, new_node_id, serial_number))

    # -- parameters (SDO) --------------------------------------------------
    def sdo_read_request(self, endpoint: Endpoint) -> int:
        """Send RxSdo READ for ``endpoint``; returns the TxSdo sequence number
        before it: an answer with a higher one came after this request."""
        with self._lock:
            seq = self._sdo_answers
        self._send(RxSdo(self.node_id, SdoOpcode.READ, endpoint.id, 0, 0))
        return seq

    def sdo_write(self, endpoint: Endpoint, value: object) -> None:
        """Send RxSdo WRITE of ``value`` (checked against the endpoint's type)."""
        self._send(RxSdo(self.node_id, SdoOpcode.WRITE, endpoint.id, 0, endpoint.encode(value)))

    def sdo_call(self, endpoint: Endpoint) -> None:
        """Call a function endpoint (a WRITE of 0 to its id)."""
        if not endpoint.is_function:
            raise ValueError(f"{endpoint.path} is not a function")
        self._send(RxSdo(self.node_id, SdoOpcode.WRITE, endpoint.id, 0, 0))

    def sdo_answer(self, endpoint_id: int) -> tuple[int, float, int] | None:
        """``(raw value, receive time, sequence number)`` of the latest TxSdo
        for the id, or None."""
        with self._lock:
            return self._sdo.get(endpoint_id)

    # WheelDriver -----------------------------------------------------------
    def arm(self) -> None:
        """Torque mode + zero torque + CLOSED_LOOP_CONTROL request."""
        self.set_torque_mode()
        self.set_motor_torque(0.0)
        self.request_state(AxisState.CLOSED_LOOP_CONTROL)

    def disarm(self) -> None:
        try:
            self.set_motor_torque(0.0)
        finally:
            self.request_state(AxisState.IDLE)

    def clear_faults(self) -> None:
        self.clear_errors()

    # -- remote requests -------------------------------------------------
    def request(self, kind: str) -> None:
        """Send an RTR for ``kind`` (every kind but "heartbeat")."""
        cls = _TYPE_OF[_check_kind(kind)]
        if not cls.RTR_REQUESTABLE:
            raise ValueError(f"{kind!r} ({cls.NAME}) cannot be requested by RTR")
        self._send(RemoteRequest.for_message(self.node_id, cls))

    def latest(self, kind: str) -> tuple[_Frame | None, float | None]:
        """``(frame, receive time)`` of the latest ``kind`` frame (None, None
        if never)."""
        _check_kind(kind)
        with self._lock:
            if kind in _LINK_KINDS:
                self._sync_link_locked()
            return self._latest[kind], self._received_at[kind]

    def request_encoder_estimates(self) -> None:
        self.request("encoder")

    def request_errors(self) -> None:
        self.request("error")

    def request_bus_voltage_current(self) -> None:
        self.request("bus")

    def request_torques(self) -> None:
        self.request("torques")

    def request_version(self) -> None:
        self.request("version")

    def request_iq(self) -> None:
        self.request("iq")

    def request_temperature(self) -> None:
        self.request("temperature")

    def request_powers(self) -> None:
        self.request("powers")

    def request_address(self) -> None:
        self.request("address")

    # -- state -------------------------------------------------------------
    def age(self, kind: str) -> float:
        """Seconds since the last ``kind`` frame arrived (inf if never)."""
        _check_kind(kind)
        with self._lock:
            if kind in _LINK_KINDS:
                self._sync_link_locked()
            at = self._received_at[kind]
        return math.inf if at is None else self._clock() - at

    def is_stale(self, kind: str, timeout_s: float) -> bool:
        return self.age(kind) > timeout_s

    def wait_for(self, kind: str, timeout_s: float, *, newer_than: float | None = None) -> bool:
        """Block until a ``kind`` frame received after ``newer_than`` (monotonic).

        For start-up and tests only; the control path uses ``snapshot()``.
        """
        _check_kind(kind)
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                self._sync_link_locked()
                at = self._received_at[kind]
                if at is not None and (newer_than is None or at > newer_than):
                    return True
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                if self._link is not None:  # the link's frames notify nobody: look again soon
                    remaining = min(remaining, 0.002)
                self._waiters += 1
                try:
                    self._cond.wait(remaining)
                finally:
                    self._waiters -= 1

    def latest_feedback(self) -> tuple[float, Heartbeat | None, EncoderEstimates | None,
                                       GetError | None, float | None, float | None,
                                       float | None]:
        """``(stamp, heartbeat, encoder, error, heartbeat_at, encoder_at,
        error_at)``: the latest of the three frames a control loop polls, with
        their monotonic receive times (None = never) and the monotonic time of
        the read. One lock, one tuple: for a loop that reads every cycle
        (``raw_snapshot()`` copies everything, ``snapshot()`` also decodes).
        """
        with self._lock:
            self._sync_link_locked()
            latest = self._latest
            at = self._received_at
            return (self._clock(), latest["heartbeat"], latest["encoder"],  # type: ignore[return-value]
                    latest["error"], at["heartbeat"], at["encoder"],
                    at["error"])

    def wheel_angle_rad(self) -> float:
        """The wheel's angle [rad] from the latest encoder estimate (NaN before
        one), as :meth:`snapshot` gives it, without decoding the rest: what a
        50 Hz odometry request needs, at a small part of the cost (it runs
        under the interpreter lock the control loop waits for)."""
        with self._lock:
            self._sync_link_locked()
            enc = self._latest["encoder"]
        if enc is None:
            return math.nan
        return enc.pos_rev * (self.direction * _TWO_PI / self.gear_ratio)

    def raw_snapshot(self) -> ODriveSnapshot:
        with self._lock:
            self._sync_link_locked()
            link = self._link
            return ODriveSnapshot(
                node_id=self.node_id,
                stamp=self._clock(),
                heartbeat=self._latest["heartbeat"],  # type: ignore[arg-type]
                encoder=self._latest["encoder"],  # type: ignore[arg-type]
                error=self._latest["error"],  # type: ignore[arg-type]
                bus=self._latest["bus"],  # type: ignore[arg-type]
                torques=self._latest["torques"],  # type: ignore[arg-type]
                received_at=MappingProxyType(dict(self._received_at)),
                last_input_at=self._last_input_at,
                last_motor_torque_nm=self._last_motor_torque,
                frames_received=self._frames,
                malformed_frames=self._malformed + (0 if link is None else
                                                    int(link.malformed_frames)),
                unknown_frames=self._unknown,
                error_frames=self._error_frames,
                send_errors=self._send_errors,
                last_malformed=self._last_malformed,
                version=self._latest["version"],  # type: ignore[arg-type]
                iq=self._latest["iq"],  # type: ignore[arg-type]
                temperature=self._latest["temperature"],  # type: ignore[arg-type]
                powers=self._latest["powers"],  # type: ignore[arg-type]
                sdo_answers=self._sdo_answers,
            )

    def snapshot(self) -> DriverState:
        with self._lock:
            arm_at = self._arm_requested_at
        raw = self.raw_snapshot()
        hb, enc, tq, bus = raw.heartbeat, raw.encoder, raw.torques, raw.bus
        scale = self.direction * _TWO_PI / self.gear_ratio
        if enc is not None:
            angle = enc.pos_rev * scale
            speed = enc.vel_rev_s * scale
        else:
            angle = speed = math.nan
        errors = int(hb.axis_error) if hb is not None else 0
        if raw.error is not None and raw.age("error") < raw.age("heartbeat"):
            errors = int(raw.error.active_errors)
        hb_at = raw.received_at["heartbeat"]
        if arm_at is not None and (hb_at is None or hb_at <= arm_at):
            status = DriveStatus.ARMING  # no heartbeat since the request yet
        elif hb is None:
            status = DriveStatus.UNKNOWN
        elif hb.axis_state == AxisState.CLOSED_LOOP_CONTROL:
            status = DriveStatus.ARMED
        elif errors:
            status = DriveStatus.FAULT
        else:
            status = DriveStatus.DISARMED
        ages = MappingProxyType({k: raw.age(k) for k in KINDS})
        last_cmd_age = math.inf if raw.last_input_at is None else raw.stamp - raw.last_input_at
        return DriverState(
            stamp=raw.stamp,
            status=status,
            wheel_angle_rad=angle,
            wheel_speed_rad_s=speed,
            rim_speed_m_s=speed * self.wheel_radius_m,
            axis_state=int(hb.axis_state) if hb is not None else int(AxisState.UNDEFINED),
            errors=errors,
            error_names=error_names(errors),
            motor_pos_rev=enc.pos_rev if enc is not None else math.nan,
            motor_vel_rev_s=enc.vel_rev_s if enc is not None else math.nan,
            torque_command_nm=self.direction * raw.last_motor_torque_nm * self.gear_ratio,
            torque_estimate_nm=(
                self.direction * tq.torque_estimate_nm * self.gear_ratio
                if tq is not None
                else math.nan
            ),
            bus_voltage_v=bus.bus_voltage_v if bus is not None else math.nan,
            bus_current_a=bus.bus_current_a if bus is not None else math.nan,
            ages=ages,
            last_command_age_s=last_cmd_age,
            malformed_frames=raw.malformed_frames,
        )

    @property
    def errors(self) -> ODriveError:
        hb = self.raw_snapshot().heartbeat
        return hb.axis_error if hb is not None else ODriveError.NONE

    def __repr__(self) -> str:
        return (
            f"ODriveAxis(node_id={self.node_id}, gear_ratio={self.gear_ratio}, "
            f"wheel_radius_m={self.wheel_radius_m}, direction={self.direction})"
        )


__all__ = ["DriveSendError", "KINDS", "ODriveAxis", "ODriveSnapshot"]
