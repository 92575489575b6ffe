"""The daemon's configuration: one TOML file, every key validated at load.

Layout (see etc/slipd.toml for a documented example)::

    [robot]        geometry, mass, gear ratio
    [can]          python-can interface, channel, bitrate (+ [can.options])
    [drives]       driver node ids, directions, timeouts, limits sent at arming
    [imu]          serial port, baud, protocol, staleness policy
    [loop]         rate, real-time scheduling, overrun policy
    [controller]   controller kind and [controller.gains] (slipd.gains names)
    [compensation] slip compensation in the kinematic loop (off by default)
    [rbf]          network layout and input scales (slipd.rbf)
    [limits]       motion, torque-rate and safety limits
    [estimation]   filter constants
    [state]        state directory and weight checkpoints
    [governor]     traction-aware references: mu_hat estimate, reference governor
    [stop]         fault reaction: stop category per fault group, controlled-stop bounds
    [log]          log level
    [recorder]     retention of the recordings directory
    [position]     position fixes over UDP

An error names the key, the value and what is allowed, e.g.
``loop.rate_hz = 5000: must be a number in [100, 2000] Hz``. Unknown keys are
errors too (a typo must not silently fall back to a default).

python-can's own configuration is honoured: a key left out of ``[can]``
(``interface``, ``channel``, ``bitrate``) is taken from python-can's sources
(``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE`` environment variables,
``~/.canrc``, ``~/can.conf``, ``./can.ini``) via ``can.util.load_config``.

Paths (``imu.port``, ``state.directory``, ``socket.path``,
``telemetry.directory``) may use one placeholder, ``${SLIPD_RUNTIME_DIR}``,
a directory of the user the daemon runs as: ``$SLIPD_RUNTIME_DIR`` if set,
else ``$XDG_RUNTIME_DIR/slipd``, else ``/tmp/slipd-<uid>``; at load it is
created mode 0700 and refused if another user owns it or others may enter
it. ``etc/virtual.toml`` uses it, so two users on one machine each reach
their own daemon; ``slipd virtual-robot --imu-link`` and slipctl's socket
default to the same directory.
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

DEFAULT_CONFIG_PATH = "/etc/slipd/slipd.toml"


class ConfigError(ValueError):
    """An invalid configuration. ``key`` is the dotted key at fault ('' = file)."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"{key}: {message}" if key else message)


def _spec(
    lo: float | None = None,
    hi: float | None = None,
    unit: str = "",
    doc: str = "",
    *,
    lo_open: bool = False,
    choices: tuple[Any, ...] | None = None,
) -> dict[str, Any]:
    return {"lo": lo, "hi": hi, "unit": unit, "doc": doc, "lo_open": lo_open,
            "choices": choices}


def _num(default: float, lo: float | None = None, hi: float | None = None, unit: str = "",
         doc: str = "", *, lo_open: bool = False) -> Any:
    return field(default=default, metadata=_spec(lo, hi, unit, doc, lo_open=lo_open))


def _choice(default: Any, choices: tuple[Any, ...], doc: str = "") -> Any:
    return field(default=default, metadata=_spec(doc=doc, choices=choices))


def _plain(default: Any, doc: str = "") -> Any:
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=_spec(doc=doc))
    return field(default=default, metadata=_spec(doc=doc))


def _ids(doc: str = "") -> Any:
    """A list of numeric ids or names (users, groups), resolved at start."""
    return field(default_factory=list, metadata={**_spec(doc=doc), "ids": True})


def _path(default: str | None, doc: str = "") -> Any:
    """A filesystem path: ``${SLIPD_RUNTIME_DIR}`` in it is expanded at load."""
    return field(default=default, metadata={**_spec(doc=doc), "path": True})


# -- the per-user runtime directory ------------------------------------------

RUNTIME_DIR_PLACEHOLDER = "${SLIPD_RUNTIME_DIR}"
RUNTIME_DIR_ENV = "SLIPD_RUNTIME_DIR"


def runtime_dir(env: Mapping[str, str] | None = None, uid: int | None = None) -> Path:
    """Where a user's daemon keeps its socket, IMU link and state when the
    configuration says ``${SLIPD_RUNTIME_DIR}``: the environment variable
    SLIPD_RUNTIME_DIR if set, else ``$XDG_RUNTIME_DIR/slipd``, else
    ``/tmp/slipd-<uid>``. Pure: nothing is created (see ensure_runtime_dir)."""
    env = os.environ if env is None else env
    uid = os.getuid() if uid is None else uid
    given = env.get(RUNTIME_DIR_ENV, "")
    if given:
        return Path(given)
    xdg = env.get("XDG_RUNTIME_DIR", "")
    if xdg and os.path.isabs(xdg):  # the XDG spec: a relative value is to be ignored
        return Path(xdg) / "slipd"
    return Path("/tmp") / f"slipd-{uid}"


def ensure_runtime_dir(path: str | os.PathLike[str], uid: int | None = None) -> Path:
    """Create ``path`` mode 0700 if missing; refuse (ConfigError) a symlink, a
    non-directory, a directory another user owns or one others can enter: in
    a shared /tmp someone else may have made it first."""
    p = Path(path)
    uid = os.getuid() if uid is None else uid
    if not p.is_absolute():
        raise ConfigError("", f"{str(p)!r} must be an absolute path")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        os.mkdir(p, 0o700)
    except FileExistsError:
        pass
    except OSError as exc:
        raise ConfigError("", f"cannot create {p}: {exc.strerror}") from None
    st = os.lstat(p)
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError("", f"{p} is not a directory (a symlink or a file); "
                          "remove it or set SLIPD_RUNTIME_DIR")
    if st.st_uid != uid:
        raise ConfigError("", f"{p} is owned by uid {st.st_uid}, not by uid {uid}; "
                          "refusing to use another user's directory (set SLIPD_RUNTIME_DIR)")
    if st.st_mode & 0o077:
        raise ConfigError("", f"{p} has mode {stat.S_IMODE(st.st_mode):04o}; "
                          f"others may enter it (chmod 700 {p})")
    return p


def expand_path(key: str, value: str, env: Mapping[str, str] | None = None,
                uid: int | None = None, *, create: bool = True) -> str:
    """``value`` with ``${SLIPD_RUNTIME_DIR}`` replaced by runtime_dir(), which
    is created and checked first (``create``); any other ``$`` is an error."""
    if "$" not in value:
        return value
    rest = value.replace(RUNTIME_DIR_PLACEHOLDER, "")
    if "$" in rest:
        raise ConfigError(key, f"{value!r}: the only placeholder is {RUNTIME_DIR_PLACEHOLDER}")
    d = runtime_dir(env, uid)
    if create:
        try:
            ensure_runtime_dir(d, uid)
        except ConfigError as exc:
            raise ConfigError(key, f"{value!r}: {exc}") from None
    return value.replace(RUNTIME_DIR_PLACEHOLDER, str(d))


@dataclass(frozen=True)
class RobotConfig:
    mass_kg: float = _num(69.263, 0.0, 1e4, "kg", lo_open=True)
    yaw_inertia_kg_m2: float = _num(4.729, 0.0, 1e4, "kg m^2", lo_open=True)
    wheel_radius_m: float = _num(0.0625, 0.0, 2.0, "m", lo_open=True)
    track_m: float = _num(0.412, 0.0, 10.0, "m", "wheel separation d", lo_open=True)
    wheel_inertia_kg_m2: float = _num(0.05, 0.0, 100.0, "kg m^2",
                                      "per wheel, rotor and gear reflected")
    gear_ratio: float = _num(20.0, 0.0, 1000.0, "", "motor revolutions per wheel revolution",
                             lo_open=True)
    # Losses (slipd identify measures them; the traction estimator's force
    # balance and the governor's coasting model use them).
    wheel_viscous_nms: float = _num(0.01, 0.0, 100.0, "N m s/rad",
                                    "per wheel, viscous friction torque per wheel speed")
    wheel_coulomb_nm: float = _num(0.05, 0.0, 100.0, "N m", "per wheel, Coulomb friction torque")
    body_drag_ns_per_m: float = _num(2.0, 0.0, 1e4, "N s/m", "drag force per body speed")
    yaw_drag_nms: float = _num(0.5, 0.0, 1e4, "N m s/rad", "drag torque per yaw rate")


@dataclass(frozen=True)
class CanConfig:
    # None = take it from python-can's own configuration.
    interface: str | None = _plain(None, "python-can interface (socketcan, pcan, virtual, ...)")
    channel: str | None = _plain(None, "channel (can0, PCAN_USBBUS1, ...)")
    bitrate: int | None = _num(None, 10_000, 1_000_000, "bit/s")  # type: ignore[arg-type]
    options: dict[str, Any] = _plain({}, "extra keyword arguments for can.Bus")
    batch_io: bool = _plain(True, "on socketcan and the udp_multicast HIL bus: drain the bus "
                            "and send both torque frames through the core (recvmmsg / "
                            "sendmmsg), not frame by frame through python-can")


@dataclass(frozen=True)
class DrivesConfig:
    protocol: str = _choice("odrive", ("odrive", "cia402"),
                            "odrive (ODrive CAN Simple, firmware 0.6), or cia402 "
                            "(CANopen drive profile, cyclic synchronous or profile torque)")
    left_node_id: int = _num(0, 0, 127, "", "ODrive: 0-63; CANopen: 1-127")
    right_node_id: int = _num(1, 0, 127)
    left_direction: int = _choice(1, (1, -1), "+1, or -1 for a mirrored motor")
    right_direction: int = _choice(1, (1, -1))
    heartbeat_timeout_s: float = _num(0.35, 0.0, 10.0, "s", lo_open=True)
    encoder_timeout_s: float = _num(0.05, 0.0, 10.0, "s", lo_open=True)
    watchdog_timeout_s: float = _num(0.1, 0.0, 10.0, "s",
                                     "the drives' configured watchdog; fed every cycle",
                                     lo_open=True)
    arm_timeout_s: float = _num(1.0, 0.0, 30.0, "s", lo_open=True)
    # A drive that arms within a few ms (a CiA 402 node answers every SYNC)
    # would start the motion on estimators reset at arming a moment before;
    # the ODrive's next heartbeat gave them ~0.1 s at rest. The same for all.
    arm_settle_s: float = _num(0.1, 0.0, 5.0, "s", "powered at zero torque at least this long "
                               "before the motion starts (the estimators, reset at arming, "
                               "see the robot at rest)")
    velocity_limit_motor_rev_s: float = _num(0.0, 0.0, 1000.0, "rev/s",
                                             "sent with Set_Limits at arming; 0 = leave as is")
    current_limit_a: float = _num(0.0, 0.0, 1000.0, "A",
                                  "sent with Set_Limits at arming; 0 = leave as is")
    send_error_streak_limit: int = _num(5, 1, 100_000, "cycles")
    torque_constant_nm_a: float = _num(0.0, 0.0, 100.0, "N m/A",
                                       "the motors' torque constant (8.27 / KV); slipd drives "
                                       "checks the drives' against it; 0 = not checked")
    endpoints_file: str | None = _path(None, "ODrive's flat_endpoints.json for the drives' "
                                       "firmware; unset = the table slipd ships (0.6.10)")
    require_watchdog: bool = _plain(True, "refuse to arm a drive whose watchdog is off or "
                                    "outside its bounds (read over SDO)")
    health_poll_period_s: float = _num(0.1, 0.0, 60.0, "s",
                                       "bus voltage, temperatures and Iq of every drive asked "
                                       "(RTR) once per period, spread over the cycles; 0 = off")
    temperature_derate_c: float = _num(80.0, 0.0, 200.0, "C",
                                       "above this (FET or motor) the torque limit falls "
                                       "linearly, to 0 at temperature_fault_c")
    temperature_fault_c: float = _num(100.0, 0.0, 200.0, "C", "fault at or above this")
    # -- CiA 402 (protocol = "cia402"; slipd.cia402_drives, firmware_io.cia402) --
    left_axis: int = _choice(0, (0, 1), "CiA 402: the axis of left_node_id (1: the second "
                             "channel of a dual-channel node, objects at 0x6800)")
    right_axis: int = _choice(0, (0, 1))
    left_eds_file: str | None = _path(None, "CiA 402: the drive maker's EDS of the left node; "
                                      "unset = slipd's virtual drive's")
    right_eds_file: str | None = _path(None, "CiA 402: the right node's EDS")
    sync_producer: bool = _plain(True, "CiA 402: slipd sends SYNC (0x080) at the end of every "
                                 "cycle; false when another master produces it")
    master_node_id: int = _num(127, 1, 127, "", "CiA 402: slipd's own heartbeat id "
                               "(0x700 + id), which the drives consume (0x1016)")
    master_heartbeat_period_s: float = _num(0.05, 0.0, 10.0, "s",
                                            "CiA 402: slipd's heartbeat period; 0 = none")
    drive_heartbeat_period_s: float = _num(0.1, 0.001, 10.0, "s",
                                           "CiA 402: the drives' producer heartbeat 0x1017")
    drive_consumer_timeout_s: float = _num(0.2, 0.001, 10.0, "s",
                                           "CiA 402: 0x1016, the drive's fault reaction "
                                           "(0x605E) after slipd's heartbeat is silent this long")
    counts_per_rev: int = _num(8192, 1, 1 << 24, "counts/rev",
                               "CiA 402: position increments per motor revolution (0x6064; "
                               "and 0x606C with velocity_unit = increments_per_s)")
    velocity_unit: str = _choice("increments_per_s", ("increments_per_s", "rpm", "0.1rpm",
                                                      "0.01rpm", "0.001rpm", "from_drive"),
                                 "CiA 402: the unit of velocity actual value 0x606C: "
                                 "position increments/s, (fractions of) motor rpm as the "
                                 "drive's SI unit velocity 0x60A9 says (EPOS4, Nanotec), or "
                                 "from_drive: read 0x60A9 at start-up")
    torque_offset: bool = _plain(False, "CiA 402: map torque offset 0x60B2 into the RPDO "
                                 "(written 0)")
    quick_stop_option: int = _num(2, -32768, 32767, "", "CiA 402 0x605A, what the drive does "
                                  "on slipd's quick stop (estop, category 0 faults): 2 = quick "
                                  "stop ramp, then switch on disabled; 5-8 hold in quick stop "
                                  "active until slipd disables at rest or after "
                                  "stop.max_duration_s")
    fault_reaction_option: int = _num(2, -32768, 32767, "", "CiA 402 0x605E: 2 = quick "
                                      "stop ramp, then fault")
    sync_miss_limit: int = _num(3, 1, 1000, "cycles", "CiA 402: SYNCs in a row without the "
                                "drive's TPDO answer before fault 27")
    emcy_storm_per_s: int = _num(20, 1, 100_000, "1/s", "CiA 402: EMCY frames within one "
                                 "second that are a storm (fault 60)")
    undervoltage_fault_v: float = _num(0.0, 0.0, 100.0, "V",
                                       "bus voltage under this faults while driving; 0 = "
                                       "derived: 80 % of the first voltage the drives report "
                                       "(19.2 V on a 24 V bus)")
    undervoltage_check: bool = _plain(True, "false: no undervoltage fault, only the drive's "
                                      "own trip level (needed to run without a bus voltage "
                                      "reading, health_poll_period_s = 0)")


@dataclass(frozen=True)
class ImuConfig:
    port: str = _path("/dev/ttyUSB0", "serial device (prefer /dev/serial/by-id/...)")
    baudrate: int = _choice(921600, (4800, 9600, 19200, 38400, 57600, 115200, 230400,
                                     460800, 921600))
    protocol: str = _choice("wit", ("wit",))
    stale_timeout_s: float = _num(0.1, 0.0, 10.0, "s", lo_open=True)
    on_stale: str = _choice("fault", ("fault", "degrade"),
                            "fault, or degrade to odometry heading with a warning")
    required_at_start: bool = _plain(True, "refuse to start without the IMU present")
    open_timeout_s: float = _num(5.0, 0.0, 600.0, "s",
                                 "at start, wait this long for the port to appear and open "
                                 "(a device or virtual robot still coming up); 0 = at once")


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float = _num(1000.0, 100.0, 2000.0, "Hz")
    realtime_priority: int = _num(50, 0, 99, "", "SCHED_FIFO priority; 0 = do not ask")
    cpu_affinity: list[int] = _plain([], "CPUs for the loop thread; [] = leave as is")
    lock_memory: bool = _plain(True, "mlockall(MCL_CURRENT | MCL_FUTURE)")
    overrun_streak_limit: int = _num(20, 1, 100_000, "cycles")
    stall_fault_s: float = _num(0.05, 0.0, 10.0, "s", "one period longer than this while "
                                "driving faults (half the drives' 0.1 s watchdog: the daemon "
                                "stops before the drives would); 0 = off")
    gc_collect_period_s: float = _num(0.1, 0.001, 10.0, "s",
                                      "young-generation collection in cycle slack")
    switch_interval_s: float = _num(0.0005, 0.00005, 0.005, "s",
                                    "Python GIL switch interval (sys.setswitchinterval)")
    spin_us: float = _num(50.0, 0.0, 200.0, "us",
                          "busy-wait the last spin_us before each deadline instead of "
                          "sleeping: removes the CPU's wake-up latency from the period, costs "
                          "up to spin_us of CPU per period; 0 = sleep all the way")


@dataclass(frozen=True)
class ControllerConfig:
    kind: str = _choice("nn", ("nn", "pd", "nn-norobust", "ct", "nn-residual"),
                        "nn: the paper's law; nn-residual: ct's nominal model plus the "
                        "network learning only the residual")
    gains: dict[str, Any] = _plain({}, "slipd.gains names; missing ones take defaults; "
                                   "numbers only, each within gain_ranges")
    gain_ranges: dict[str, Any] = _plain({}, "[lo, hi] per gain name: the range the "
                                         "configured gains and `slipctl gains set` must keep "
                                         "to; a gain left out has slipd.gains.GAIN_RANGES' "
                                         "(which these may only narrow)")


@dataclass(frozen=True)
class CompensationConfig:
    """Slip compensation in the kinematic loop (the equations are in
    csrc/include/core/slipd/compensation.hpp and ARCHITECTURE.md): integral action
    on the along-track and cross-track errors, a velocity limit on the outer
    loop's command, wheel references divided by (1 - estimated slip)."""

    enabled: bool = _plain(False, "apply the terms below (off: the paper's Eq. 10-12 as is)")
    ki_along_1ps2: float = _num(1.0, 0.0, 1000.0, "1/s^2", "integral gain on the "
                                "along-track error x_e; 0 = none")
    ki_cross_1pm2s: float = _num(2.0, 0.0, 1000.0, "1/(m^2 s)", "integral gain on the "
                                 "cross-track error y_e (times v_r, like k2); 0 = none")
    integral_max_mps: float = _num(0.1, 0.0, 10.0, "m/s", "bound on the along-track "
                                   "integral term (anti-windup)")
    integral_max_radps: float = _num(0.2, 0.0, 50.0, "rad/s", "bound on the cross-track "
                                     "integral term (anti-windup)")
    velocity_limit: bool = _plain(True, "limit |v_c| to limits.v_max_mps * (1 + v_margin): a "
                                  "reference the robot cannot follow is slowed, not chased")
    v_margin: float = _num(0.1, 0.0, 1.0, "", "share above limits.v_max_mps the outer loop "
                           "may command to catch up")
    slip: bool = _plain(True, "divide each wheel reference by (1 - the estimated slip), "
                        "paper Eq. 7")
    slip_max: float = _num(0.05, 0.0, 0.5, "", "largest |slip| the correction uses (a "
                           "sliding wheel must not be asked to spin ever faster)")
    slip_filter_tau_s: float = _num(0.25, 0.0, 100.0, "s", "low-pass of the slip the "
                                    "correction uses (steady slip only; held while the "
                                    "traction estimator judges a wheel sliding)", lo_open=True)


@dataclass(frozen=True)
class RbfConfig:
    levels: int = _num(2, 2, 5)
    dims: list[int] = _plain([4, 5, 6, 7], "network input dimensions the grid spans")
    width_factor: float = _num(1.0, 0.0, 100.0, "", lo_open=True)
    path_error_m: float = _num(0.02, 0.0, 10.0, "m", lo_open=True)
    speed_error_mps: float = _num(0.1, 0.0, 10.0, "m/s", lo_open=True)
    speed_mps: float = _num(1.0, 0.0, 10.0, "m/s", lo_open=True)
    accel_mps2: float = _num(1.0, 0.0, 100.0, "m/s^2", lo_open=True)


@dataclass(frozen=True)
class LimitsConfig:
    v_max_mps: float = _num(1.0, 0.0, 10.0, "m/s", lo_open=True)
    a_max_mps2: float = _num(1.0, 0.0, 50.0, "m/s^2", lo_open=True)
    d_max_mps2: float = _num(1.0, 0.0, 50.0, "m/s^2", "deceleration, also used to stop",
                             lo_open=True)
    j_max_mps3: float = _num(4.0, 0.0, 1000.0, "m/s^3", "0 = trapezoidal profiles")
    a_lat_max_mps2: float = _num(1.0, 0.0, 50.0, "m/s^2", lo_open=True)
    w_max_radps: float = _num(2.0, 0.0, 50.0, "rad/s", "velocity mode", lo_open=True)
    dw_max_radps2: float = _num(4.0, 0.0, 500.0, "rad/s^2", "velocity mode", lo_open=True)
    torque_rate_max_nm_per_s: float = _num(400.0, 0.0, 1e6, "N m/s", lo_open=True)
    tracking_error_max_m: float = _num(0.5, 0.0, 100.0, "m", lo_open=True)
    heading_error_max_rad: float = _num(1.0, 0.0, math.pi, "rad", lo_open=True)
    weight_norm_max: float = _num(1000.0, 0.0, 1e9, "", "||W||_F beyond this faults",
                                  lo_open=True)
    command_timeout_s: float = _num(0.5, 0.0, 60.0, "s", "velocity mode; 0 = none")
    stop_settle_s: float = _num(0.3, 0.0, 10.0, "s", "hold at rest before disarming")
    # At rest means the robot, not only its wheels: on ice the wheels can
    # stand while the body slides. The body's speed is the traction
    # observer's (the wheel forces corrected by the position fixes), averaged
    # over the stop_settle_s the wheels stood (at rest that mean scatters by
    # 0.012-0.015 m/s, 1 sigma, over 0.3 s with 5 mm fixes at 20 Hz). Without
    # a position fix used within estimation.fix_max_age_s the wheels alone
    # count.
    stop_body_speed_max_mps: float = _num(0.03, 0.0, 10.0, "m/s", "at rest: the body's "
                                          "mean speed over stop_settle_s below this too; "
                                          "0 = the wheels alone")
    workspace_half_width_m: float = _num(1000.0, 0.0, 1e6, "m", "plans and position fixes "
                                         "stay within |x|, |y| <= this", lo_open=True)
    plan_max_mb: float = _num(32.0, 1.0, 256.0, "MB", "a plan's reference tables at most "
                              "(64 bytes per loop period, 128 governed: 32 MB is 250 s at "
                              "1 kHz governed); a longer plan is refused: split it")


@dataclass(frozen=True)
class EstimationConfig:
    heading_gain_per_s: float = _num(5.0, 0.0, 1000.0, "1/s",
                                     "complementary filter: weight of the IMU yaw")
    imu_yaw_offset_rad: float = _num(0.0, -math.pi, math.pi, "rad",
                                     "world heading = IMU yaw + offset")
    position_fix_noise_m: float = _num(0.005, 0.001, 100.0, "m", "default 1-sigma of a fix "
                                       "(a fix's own sigma must be in [0.001, 100] m)")
    fix_gate_sigma: float = _num(6.0, 0.0, 1000.0, "", "fixes farther than this many sigma "
                                 "(Mahalanobis, against the estimate) are not fused, only "
                                 "counted and warned about; 0 = no gate")
    relocalise_fixes: int = _num(5, 0, 1000, "fixes", "this many gated fixes in a row that "
                                 "agree with each other move the pose to them (a "
                                 "re-localisation, warned about); 0 = never")
    odometry_noise_m_per_sqrt_m: float = _num(0.01, 0.0, 10.0, "m/sqrt(m)", lo_open=True)
    slip_process_noise_per_sqrt_s: float = _num(0.5, 0.0, 100.0, "1/sqrt(s)", lo_open=True)
    slip_filter_tau_s: float = _num(0.05, 0.0, 10.0, "s", lo_open=True)
    steady_slip_process_noise_per_sqrt_s: float = _num(
        0.01, 0.0, 100.0, "1/sqrt(s)", "random walk of the steady-slip channel (the slip "
        "[compensation] corrects the wheel references by)", lo_open=True)
    fix_max_age_s: float = _num(0.5, 0.0, 10.0, "s", "older position fixes are dropped",
                                lo_open=True)
    fix_timeout_s: float = _num(0.0, 0.0, 60.0, "s", "while driving, no position fix used "
                                "for this long (from arming) is fault 32 POSITION_FIXES_LOST; "
                                "0 = fixes are optional (odometry and IMU alone)")


@dataclass(frozen=True)
class StateConfig:
    directory: str = _path("/var/lib/slipd", "weights and run state")
    checkpoint_period_s: float = _num(30.0, 0.0, 86400.0, "s", "0 = only on stop")
    restore_weights: bool = _plain(True)
    restore_steady_slip: bool = _plain(True, "start the estimator's steady-slip channel from "
                                       "the one the last checkpoint saved (slipd.steady_slip)")


@dataclass(frozen=True)
class SocketConfig:
    enabled: bool = _plain(True, "serve the control and status socket")
    path: str = _path("/run/slipd/slipd.sock", "Unix socket path")
    mode: int = _num(0o660, 0, 0o777, "", "file mode; TOML takes octal, e.g. 0o660")
    group: str | None = _plain(None, "group owning the socket (default: the daemon's)")
    control_uids: list[int | str] = _ids("uids or user names that may send mutating commands "
                                     "(root and the daemon's own user always may)")
    control_gids: list[int | str] = _ids("gids or group names likewise (e.g. "
                                         "\"slipd-operators\", systemd/slipd.sysusers.conf); "
                                         "the peer's supplementary groups count")
    max_requests_per_s: float = _num(500.0, 10.0, 100000.0, "1/s",
                                     "requests beyond this are delayed, not served at once")
    max_busy_share: float = _num(0.1, 0.01, 1.0, "", "at most this share of one core goes to "
                                 "serving requests; the control loop shares the interpreter")
    control_socket: bool = _plain(True, "also serve the control socket beside path "
                                  "(slipd-control.sock for slipd.sock): stops never queue "
                                  "behind other users' connections")
    control_group: str | None = _plain(None, "group that may open the control socket (mode "
                                       "0660); default: none (mode 0600, the daemon's user "
                                       "and root)")
    max_connections: int = _num(64, 2, 4096, "", "open connections at most")
    reserved_control_connections: int = _num(8, 1, 4095, "", "of max_connections, kept for "
                                             "peers that may control (a stop always finds one)")
    max_connections_per_uid: int = _num(16, 1, 4096, "", "connections one uid (control "
                                        "users too) may hold on each socket")
    max_control_connections: int = _num(16, 1, 4096, "", "the control socket's own table "
                                        "(the public socket's connections never take these); "
                                        "stop and estop that find it full go through the stop "
                                        "socket")
    idle_timeout_s: float = _num(60.0, 0.1, 86400.0, "s", "a connection silent this long is "
                                 "closed", lo_open=False)
    read_timeout_s: float = _num(5.0, 0.1, 600.0, "s", "a frame must arrive whole within this")
    slow_timeout_s: float = _num(4.0, 0.1, 600.0, "s", "planning, weight files and "
                                 "recordings answer within this or change nothing")
    realtime: bool = _plain(True, "serve requests at SCHED_FIFO one below [loop] "
                            "realtime_priority (when that is above 1): a request holding the "
                            "interpreter lock the loop waits for is then not preempted by the "
                            "machine's other work; max_busy_share still bounds its CPU")

    def realtime_priority(self, loop_priority: int) -> int:
        """The socket thread's SCHED_FIFO priority (0: the normal class)."""
        return loop_priority - 1 if self.realtime and loop_priority > 1 else 0

    def server_limits(self) -> Any:
        """The control server's limits (slipd.control.server.ServerLimits)."""
        from slipd.control.server import ServerLimits

        return ServerLimits(self.max_connections, self.reserved_control_connections,
                            self.max_connections_per_uid, self.idle_timeout_s,
                            self.read_timeout_s, self.slow_timeout_s,
                            self.max_control_connections)


@dataclass(frozen=True)
class TelemetryConfig:
    recorder_s: float = _num(30.0, 1.0, 600.0, "s", "flight recorder length (per-cycle rows)")
    dump_on_fault: bool = _plain(True, "write the recorder to a file on every fault")
    directory: str | None = _path(None, "recordings (default: <state.directory>/recordings)")
    # Recordings are MCAP files (slipd.telemetry); the rest is the
    # optional live view and metrics, both off by default and on loopback.
    compression: str = _choice("zstd", ("zstd", "lz4", "none"),
                               "MCAP chunk compression of recordings")
    live: bool = _plain(False, "Foxglove WebSocket live view (pip install 'slipd[telemetry]')")
    live_address: str = _plain("127.0.0.1", "address the live view listens on")
    live_port: int = _num(8765, 0, 65535, "", "TCP port of the live view (0: any free one)")
    live_decimation: int = _num(10, 1, 100000, "cycles", "publish every Nth cycle "
                                "(10 at 1 kHz: 100 Hz)")
    metrics: bool = _plain(False, "Prometheus metrics endpoint (pip install "
                           "'slipd[telemetry]')")
    metrics_address: str = _plain("127.0.0.1", "address the metrics endpoint listens on")
    metrics_port: int = _num(9108, 0, 65535, "", "TCP port of the metrics endpoint (0: any "
                             "free one)")
    allow_remote: bool = _plain(False, "let live_address and metrics_address be other than "
                                "loopback (a warning is printed; nothing is authenticated)")


@dataclass(frozen=True)
class PositionConfig:
    """Absolute position fixes over UDP (slipd.position_udp: the datagram
    format and its time bases)."""

    udp: str | None = _plain(None, "HOST:PORT to take fixes on (msgpack datagrams); unset "
                             "= none (slipctl fix and the socket still take them)")
    allow_remote: bool = _plain(False, "let udp be other than a loopback address (a localiser "
                                "on another computer; the unit's IPAddressAllow= must "
                                "admit it too)")
    max_clock_offset_s: float = _num(0.05, 0.0, 10.0, "s", "a fix stamped later than now by "
                                     "more than this is refused (t_realtime_s: the clocks' "
                                     "synchronisation, chrony or PTP, must be better)")


@dataclass(frozen=True)
class RecorderConfig:
    """Retention of the recordings directory (slipd.retention)."""

    keep_files: int = _num(20, 0, 100_000, "files", "recordings kept at most, the oldest "
                           "removed first (never the one being written); 0 = no limit")
    keep_bytes: int = _num(500_000_000, 0, 1 << 50, "bytes", "their total size at most "
                           "(a fault dump is 16-21 MB); 0 = no limit")


@dataclass(frozen=True)
class GovernorConfig:
    """Traction-aware references (slipd.traction, slipd.governor)."""

    enabled: bool = _plain(True, "govern trajectories by the estimated grip (mu_hat is "
                           "estimated and reported either way)")
    margin: float = _num(0.85, 0.0, 1.0, "", "share of the estimated friction accelerating "
                         "may use", lo_open=True)
    brake_margin: float = _num(0.8, 0.0, 1.0, "", "share braking may use", lo_open=True)
    probe_gain: float = _num(0.5, 0.0, 10.0, "", "extra acceleration budget at zero "
                             "confidence (finds out whether more grip is there)")
    lead_target_m: float = _num(0.05, 0.0, 10.0, "m", "lead the reference may keep over the "
                                "robot along the path", lo_open=True)
    lead_gain_1ps: float = _num(5.0, 0.0, 1000.0, "1/s", "reference speed per metre of lead "
                                "error", lo_open=True)
    lead_max_m: float = _num(0.15, 0.0, 10.0, "m", "the reference waits at this lead",
                             lo_open=True)
    wait_decel_mps2: float = _num(2.0, 0.0, 50.0, "m/s^2", "how hard the reference may slow "
                                  "to wait for the robot", lo_open=True)
    driven_load_share: float = _num(0.8, 0.0, 1.0, "", "share of the weight on the driven "
                                    "wheels", lo_open=True)
    mu_prior: float = _num(1.2, 0.01, 5.0, "", "prior and upper bound of the peak friction "
                           "coefficient")
    # A wheel counts as sliding (working at its friction peak) beyond both
    # (and beyond 4 sigma of the speed noise the fixes leave, which the
    # estimator learns). The defaults are the core's, the one set the
    # simulations use too (tests/governor/test_estimator_params.py).
    slip_threshold: float = _num(0.1, 0.0, 1.0, "", "slip ratio of a sliding wheel",
                                 lo_open=True)
    slip_speed_threshold_mps: float = _num(0.12, 0.0, 10.0, "m/s", "slip speed of a sliding "
                                           "wheel", lo_open=True)
    # ... beyond what a model off by these shares can make of the body speed
    # (the real wheel inertia and mass as low as 1 - share of [robot]'s).
    slide_inertia_error: float = _num(0.6, 0.0, 1.0, "", "share of [robot] wheel_inertia_kg_m2 "
                                      "the real wheel may lack without a false slide")
    slide_mass_error: float = _num(0.3, 0.0, 0.9, "", "share of [robot] mass_kg the real robot "
                                   "may lack without a false slide")
    # Grip before slip (slipd.governor): braking planned from a
    # lower confidence bound on mu, and short deceleration probes before the
    # bound's braking curve binds.
    probing: bool = _plain(True, "plan braking from a lower confidence bound on mu and probe "
                           "the floor's grip (a short deceleration) before the stop needs it")
    mu_assured: float = _num(0.04, 0.0, 5.0, "", "grip every floor is assumed to give (the "
                             "bound's floor; ice ~0.05)", lo_open=True)
    grip_hold_m: float = _num(1.5, 0.0, 100.0, "m", "grip the floor has shown is trusted this "
                              "far of travel ...")
    grip_fade_m: float = _num(0.5, 0.0, 100.0, "m", "... then fades with this e-folding "
                              "distance", lo_open=True)
    probe_accept: float = _num(0.95, 0.0, 1.0, "", "grip shown within this share of the need "
                               "covers it", lo_open=True)
    probe_lead_s: float = _num(0.25, 0.0, 10.0, "s", "probe this long before the bound's "
                               "braking curve binds")
    probe_duration_s: float = _num(0.3, 0.0, 10.0, "s", "longest probe", lo_open=True)
    probe_jerk_mps3: float = _num(10.0, 0.0, 1000.0, "m/s^3", "least jerk into and out of a "
                                  "probe (at least 10 a_need / probe_duration_s)",
                                  lo_open=True)
    probe_min_speed_mps: float = _num(0.1, 0.0, 10.0, "m/s", "no probe below this reference "
                                      "speed")
    probe_confidence_max: float = _num(0.25, 0.0, 1.0, "", "no probe while mu_hat's confidence "
                                       "is above this (a recent slide measured the floor)")
    # The traction map (slipd.traction_map): measured mu_hat by
    # floor position, the prior of the next pass, kept in the state directory.
    traction_map: bool = _plain(True, "remember mu_hat by floor position and plan the next "
                                "pass's braking from it (<state.directory>/traction_map)")
    map_cell_m: float = _num(0.25, 0.01, 10.0, "m", "traction map cell size")
    map_memory_s: float = _num(3600.0, 1.0, 1e7, "s", "a remembered cell's confidence decays "
                               "with this time constant (floors change)")


_CATEGORY_DOC = ("stop category (IEC 60204-1): 1 = brake along the path at the floor's "
                 "grip, then idle the drives; 0 = idle the drives at once (the robot coasts)")


@dataclass(frozen=True)
class StopConfig:
    """Fault reaction (slipd.safety: FAULT_GROUPS, FAULT_STOP). Drive faults,
    NaN measurements, a controller that refuses its input and a dead loop
    always stop in category 0: nothing is left to brake with."""

    imu: int = _choice(1, (0, 1), "IMU_STALE (30): " + _CATEGORY_DOC)
    fixes: int = _choice(1, (0, 1), "POSITION_FIXES_LOST (32)")
    tracking: int = _choice(1, (0, 1), "TRACKING_ERROR, HEADING_ERROR (40, 41)")
    weights: int = _choice(0, (0, 1), "WEIGHT_NORM (42): the network's output is suspect")
    overrun: int = _choice(0, (0, 1), "OVERRUN_STREAK (50): the loop that would brake is late")
    operator: int = _choice(1, (0, 1), "slipctl stop and SIGTERM: 1 brakes along the path "
                            "at [limits] d_max_mps2 and the grip; 0 idles at once")
    decel_max_mps2: float = _num(2.0, 0.0, 50.0, "m/s^2", "a category 1 fault brakes at "
                                 "brake_margin * mu_hat * g * driven_load_share, at most this",
                                 lo_open=True)
    decel_min_mps2: float = _num(0.2, 0.0, 50.0, "m/s^2", "and at least this (an estimate "
                                 "of no grip must not mean no braking)", lo_open=True)
    max_duration_s: float = _num(5.0, 0.0, 60.0, "s", "a controlled stop (fault or operator) "
                                 "idles the drives after this, at rest or not", lo_open=True)
    divergence_m: float = _num(0.25, 0.0, 10.0, "m", "pose error growth during a controlled "
                               "stop that escalates it to category 0", lo_open=True)

    def categories(self) -> dict[str, int]:
        """Per fault group (slipd.safety.FAULT_GROUPS) its category."""
        return {"imu": self.imu, "fixes": self.fixes, "tracking": self.tracking,
                "weights": self.weights, "overrun": self.overrun}


@dataclass(frozen=True)
class Ros2Config:
    """`slipd ros2-bridge` (slipd.ros2): ROS 2 topics and services over DDS.
    Defaults are diff_drive_controller's (Jazzy)."""

    distro: str = _choice("jazzy", ("jazzy", "humble"), "ROS 2 message definitions (rosbags')")
    domain_id: int = _num(0, 0, 232, "", "DDS domain (ROS_DOMAIN_ID)")
    interface: str = _plain("lo", "network interface DDS uses; lo: loopback only, multicast "
                            "off, peer 127.0.0.1; any other is used with a warning")
    namespace: str = _plain("/", "ROS namespace of every relative name")
    node_name: str = _plain("slipd", "node name: services are ~/estop, ~/stop, ~/reset")
    cmd_vel_topic: str = _plain("cmd_vel", "velocity commands in")
    cmd_vel_stamped: bool = _plain(True, "cmd_vel is geometry_msgs/msg/TwistStamped (Jazzy); "
                                   "false: Twist (Humble, Nav2's default)")
    cmd_vel_timeout_s: float = _num(0.5, 0.0, 60.0, "s", "no cmd_vel this long: brake to "
                                    "rest at the floor's grip, not latched (0 = never)",
                                    lo_open=True)
    initialpose_topic: str = _plain("initialpose", "geometry_msgs/msg/PoseWithCovariance"
                                    "Stamped in, taken as position fixes")
    odom_topic: str = _plain("odom", "nav_msgs/msg/Odometry out")
    joint_states_topic: str = _plain("joint_states", "sensor_msgs/msg/JointState out")
    diagnostics_topic: str = _plain("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray out")
    odom_frame_id: str = _plain("odom", "frame of odom's pose")
    base_frame_id: str = _plain("base_link", "the robot's frame (odom's child frame)")
    enable_odom_tf: bool = _plain(True, "publish odom -> base_link on /tf")
    left_wheel_joint: str = _plain("left_wheel_joint", "joint_states name of the left wheel")
    right_wheel_joint: str = _plain("right_wheel_joint", "joint_states name of the right wheel")
    publish_rate_hz: float = _num(50.0, 0.0, 1000.0, "Hz", "odom, tf and joint_states",
                                  lo_open=True)
    diagnostics_rate_hz: float = _num(1.0, 0.0, 100.0, "Hz", "/diagnostics", lo_open=True)
    yaw_sigma_rad: float = _num(0.01, 0.0, 10.0, "rad", "odom's yaw standard deviation "
                                "(the IMU heading's)", lo_open=True)
    speed_sigma_mps: float = _num(0.01, 0.0, 10.0, "m/s", "odom's forward speed standard "
                                  "deviation", lo_open=True)
    yaw_rate_sigma_radps: float = _num(0.01, 0.0, 10.0, "rad/s", "odom's yaw rate standard "
                                       "deviation", lo_open=True)
    reconnect_s: float = _num(0.5, 0.01, 60.0, "s", "retry the daemon's socket this often "
                              "when it is gone")


@dataclass(frozen=True)
class LogConfig:
    level: str = _choice("info", ("debug", "info", "warning", "error"))


def _by_name(params_type: Any, *sections: Any, **derived: Any) -> Any:
    """``params_type(...)`` with each of its fields that a section has (by
    name) taken from that section, plus ``derived``; the rest at their
    defaults."""
    names = {f.name for f in dataclasses.fields(params_type)}
    values = {f.name: getattr(sec, f.name) for sec in sections for f in dataclasses.fields(sec)
              if f.name in names}
    return params_type(**values, **derived)


@dataclass(frozen=True)
class Config:
    robot: RobotConfig = field(default_factory=RobotConfig)
    can: CanConfig = field(default_factory=CanConfig)
    drives: DrivesConfig = field(default_factory=DrivesConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    compensation: CompensationConfig = field(default_factory=CompensationConfig)
    rbf: RbfConfig = field(default_factory=RbfConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    estimation: EstimationConfig = field(default_factory=EstimationConfig)
    state: StateConfig = field(default_factory=StateConfig)
    log: LogConfig = field(default_factory=LogConfig)
    socket: SocketConfig = field(default_factory=SocketConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    position: PositionConfig = field(default_factory=PositionConfig)
    governor: GovernorConfig = field(default_factory=GovernorConfig)
    stop: StopConfig = field(default_factory=StopConfig)
    ros2: Ros2Config = field(default_factory=Ros2Config)
    source: str = "<defaults>"

    # -- derived objects -----------------------------------------------------
    @property
    def traction_map_path(self) -> Path:
        """Where the traction map is kept (slipd.traction_map)."""
        return Path(self.state.directory) / "traction_map.msgpack"

    @property
    def steady_slip_path(self) -> Path:
        """Where the learnt steady slip is kept (slipd.steady_slip)."""
        return Path(self.state.directory) / "steady_slip.msgpack"

    @property
    def weights_path(self) -> Path:
        return Path(self.state.directory) / "weights.msgpack"

    @property
    def recordings_dir(self) -> Path:
        d = self.telemetry.directory
        return Path(d) if d else Path(self.state.directory) / "recordings"

    def robot_params(self) -> Any:
        from slipd_core import RobotParams

        p = RobotParams()
        r = self.robot
        p.mass_kg, p.yaw_inertia_kg_m2 = r.mass_kg, r.yaw_inertia_kg_m2
        p.wheel_radius_m, p.track_m = r.wheel_radius_m, r.track_m
        p.wheel_inertia_kg_m2 = r.wheel_inertia_kg_m2
        return p

    def gains(self) -> Any:
        from slipd.gains import gains_from_dict

        return gains_from_dict(self.controller.gains, base=_default_gains(),
                               numbers_only=True, ranges=self.gain_ranges())

    def gain_ranges(self) -> dict[str, tuple[float, float, bool]]:
        """The range of every gain (slipd.gains.GAIN_RANGES, narrowed by
        controller.gain_ranges)."""
        from slipd.gains import narrowed_ranges

        return narrowed_ranges(self.controller.gain_ranges)

    def rbf_layout(self) -> Any:
        from slipd.rbf import InputScale, grid_layout

        r = self.rbf
        scale = InputScale(r.path_error_m, r.speed_error_mps, r.speed_mps, r.accel_mps2)
        return grid_layout(scale, r.levels, tuple(r.dims), r.width_factor)

    def motion_limits(self) -> Any:
        from slipd.trajectory import MotionLimits

        lim = self.limits
        return MotionLimits(lim.v_max_mps, lim.a_max_mps2, lim.d_max_mps2,
                            lim.j_max_mps3 if lim.j_max_mps3 > 0 else math.inf,
                            lim.a_lat_max_mps2)

    def traction_params(self) -> Any:
        """The core's traction estimator parameters for this robot
        (``slipd_core.TractionEstimatorParams``, what the loop's Cycle takes):
        slipd.traction.TractionEstimatorParams with every field [robot] or
        [governor] names taken from there, validated (ValueError names the
        parameter)."""
        from slipd.traction import TractionEstimatorParams, core_params

        return core_params(_by_name(TractionEstimatorParams, self.robot, self.governor))

    def compensation_params(self) -> Any:
        """The core's ``CompensationParams`` from [compensation] and
        limits.v_max_mps, validated (ValueError names the parameter)."""
        from slipd_core import CompensationParams, validate_compensation_params

        c = self.compensation
        p = CompensationParams()
        p.enabled = c.enabled
        p.ki_along_1ps2, p.ki_cross_1pm2s = c.ki_along_1ps2, c.ki_cross_1pm2s
        p.integral_max_mps, p.integral_max_radps = c.integral_max_mps, c.integral_max_radps
        p.v_max_mps = self.limits.v_max_mps if c.velocity_limit else 0.0
        p.v_margin = c.v_margin
        p.slip, p.slip_max, p.slip_filter_tau_s = c.slip, c.slip_max, c.slip_filter_tau_s
        validate_compensation_params(p)
        return p

    def governor_params(self) -> Any:
        """slipd.governor.GovernorParams: every field [governor] names, and
        the body drag per mass from [robot]."""
        from slipd.governor import GovernorParams

        r = self.robot
        return _by_name(GovernorParams, self.governor,
                        drag_per_mass_1ps=r.body_drag_ns_per_m / r.mass_kg)

    def can_bus_config(self) -> dict[str, Any]:
        """interface/channel/bitrate merged with python-can's own configuration."""
        return resolve_can(self.can)

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("source")
        return d


def _default_gains() -> Any:
    """The traction scenarios' tuned gains (slipd.scenarios._traction): the
    defaults a config without [controller.gains] runs with."""
    from slipd.gains import gains_from_dict

    return gains_from_dict(DEFAULT_GAINS)


DEFAULT_GAINS: dict[str, Any] = {
    "kv": 50, "lambda": 5, "ks": 0.3, "phi": 0.02, "adapt_gain": 200,
    "kappa": 0.01, "w_max": 100, "tau_max": 20,
}


def resolve_can(can_cfg: CanConfig) -> dict[str, Any]:
    """{interface, channel, bitrate, options}: explicit keys win, the rest comes
    from python-can's configuration (environment, ~/.canrc, can.ini)."""
    import can.util

    given: dict[str, Any] = {}
    if can_cfg.interface is not None:
        given["interface"] = can_cfg.interface
    if can_cfg.channel is not None:
        given["channel"] = can_cfg.channel
    if can_cfg.bitrate is not None:
        given["bitrate"] = can_cfg.bitrate
    try:
        merged = can.util.load_config(config=given)
    except Exception as exc:  # python-can raises its own and ValueError
        raise ConfigError(
            "can.interface",
            f"no CAN interface given and python-can's configuration has none ({exc})",
        ) from None
    if merged.get("channel") is None:
        raise ConfigError("can.channel", "no channel given and python-can's configuration has none")
    bitrate = merged.get("bitrate")
    return {
        "interface": str(merged["interface"]),
        "channel": merged["channel"],
        "bitrate": int(bitrate) if bitrate is not None else None,
        "options": dict(can_cfg.options),
    }


# -- loading -------------------------------------------------------------------

def _section_types() -> dict[str, type]:
    return {
        "robot": RobotConfig, "can": CanConfig, "drives": DrivesConfig, "imu": ImuConfig,
        "loop": LoopConfig, "controller": ControllerConfig,
        "compensation": CompensationConfig, "rbf": RbfConfig,
        "limits": LimitsConfig, "estimation": EstimationConfig, "state": StateConfig,
        "log": LogConfig, "socket": SocketConfig, "telemetry": TelemetryConfig,
        "recorder": RecorderConfig, "position": PositionConfig,
        "governor": GovernorConfig, "stop": StopConfig, "ros2": Ros2Config,
    }


def _describe(meta: Mapping[str, Any]) -> str:
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if meta.get("lo_open") else "["
    return f"{left}{lo:g}, {hi:g}]{unit}"


def _check_value(key: str, f: dataclasses.Field, value: Any) -> Any:
    meta = f.metadata
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
    tname = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    shown = repr(value)
    if meta.get("choices") is not None:
        choices = meta["choices"]
        if isinstance(value, bool) or value not in choices:
            allowed = ", ".join(repr(c) for c in choices)
            raise ConfigError(key, f"{shown} is not allowed; one of {allowed}")
        return value
    if meta.get("lo") is not None:
        is_int = tname.startswith("int")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            is_int and not isinstance(value, int)
        ):
            kind = "an integer" if is_int else "a number"
            raise ConfigError(key, f"{shown} must be {kind} in {_describe(meta)}")
        v = float(value)
        lo, hi = meta["lo"], meta["hi"]
        bad_lo = v <= lo if meta["lo_open"] else v < lo
        if not math.isfinite(v) or bad_lo or v > hi:
            kind = "an integer" if is_int else "a number"
            raise ConfigError(key, f"{shown} must be {kind} in {_describe(meta)}")
        return int(value) if is_int else v
    # plain keys: type follows the default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(key, f"{shown} must be true or false")
    elif meta.get("ids"):
        if not isinstance(value, list) or not all(
            (isinstance(x, int) and not isinstance(x, bool) and x >= 0)
            or (isinstance(x, str) and x) for x in value
        ):
            raise ConfigError(key, f"{shown} must be a list of ids >= 0 or names")
    elif isinstance(default, list):
        if not isinstance(value, list) or not all(
            isinstance(x, int) and not isinstance(x, bool) for x in value
        ):
            raise ConfigError(key, f"{shown} must be a list of integers")
    elif isinstance(default, dict):
        if not isinstance(value, dict):
            raise ConfigError(key, f"{shown} must be a table")
    elif isinstance(default, str) or default is None:
        if not isinstance(value, str) or not value:
            raise ConfigError(key, f"{shown} must be a non-empty string")
        if meta.get("path"):
            return expand_path(key, value)
    return value


# Keys slipd no longer has, with what to do instead: refused rather than
# ignored, so that a file that asks for something gone does not seem to get it.
REMOVED_KEYS = {
    "can.receive": "removed: the control loop is the bus's one receiver (what \"loop\" did); "
                   "delete this line",
    "imu.receive": "removed: the control loop reads the IMU's port (what \"loop\" did); "
                   "delete this line",
}


def _build_section(name: str, cls: type, table: Any) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(name, f"{table!r} must be a table ([{name}])")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{name}.{key}"
        if dotted in REMOVED_KEYS:
            raise ConfigError(dotted, REMOVED_KEYS[dotted])
        if key not in fields:
            raise ConfigError(dotted, f"unknown key; known keys of [{name}]: {', '.join(fields)}")
        values[key] = _check_value(dotted, fields[key], value)
    return cls(**values)


def _cross_checks(cfg: Config) -> None:
    sc = cfg.socket
    if sc.mode == 0 or sc.mode & 0o002:
        raise ConfigError("socket.mode", f"{sc.mode:#o} must let the daemon's group in and "
                          "nobody else write (e.g. 0o660); 0 locks everyone out, o+w lets "
                          "anyone send")
    if sc.reserved_control_connections >= sc.max_connections:
        raise ConfigError("socket.reserved_control_connections",
                          f"{sc.reserved_control_connections} must be below "
                          f"socket.max_connections = {sc.max_connections}")
    if cfg.position.udp is not None:
        from slipd.position_udp import parse_address

        try:
            parse_address(cfg.position.udp, cfg.position.allow_remote)
        except ValueError as exc:
            raise ConfigError("position.udp", str(exc)) from None
    from slipd.telemetry import is_loopback

    tm = cfg.telemetry
    for key, addr in (("telemetry.live_address", tm.live_address),
                      ("telemetry.metrics_address", tm.metrics_address)):
        if not is_loopback(addr) and not tm.allow_remote:
            raise ConfigError(key, f"{addr!r} is not a loopback address; serving other "
                              "machines needs telemetry.allow_remote = true")
    if tm.live and tm.metrics and tm.live_port == tm.metrics_port != 0:
        raise ConfigError("telemetry.metrics_port", f"{tm.metrics_port} is also "
                          "telemetry.live_port")
    gv = cfg.governor
    if gv.lead_max_m <= gv.lead_target_m:
        raise ConfigError("governor.lead_max_m",
                          f"{gv.lead_max_m:g} m must exceed governor.lead_target_m = "
                          f"{gv.lead_target_m:g} m")
    try:
        cfg.traction_params()
        cfg.governor_params()
    except ValueError as exc:
        raise ConfigError("governor", str(exc)) from None
    d = cfg.drives
    if d.undervoltage_check and d.health_poll_period_s == 0:
        raise ConfigError("drives.undervoltage_check",
                          "the undervoltage check needs the drives' bus voltage, which "
                          "drives.health_poll_period_s = 0 never reads: poll it, or set "
                          "drives.undervoltage_check = false to run without the check")
    if d.temperature_derate_c >= d.temperature_fault_c:
        raise ConfigError("drives.temperature_derate_c",
                          f"{d.temperature_derate_c:g} C must be below drives.temperature_fault_c"
                          f" ({d.temperature_fault_c:g} C)")
    if d.protocol == "cia402":
        for key, nid in (("drives.left_node_id", d.left_node_id),
                         ("drives.right_node_id", d.right_node_id)):
            if nid < 1:
                raise ConfigError(key, f"{nid} is not a CANopen node id (1-127)")
        if (d.left_node_id, d.left_axis) == (d.right_node_id, d.right_axis):
            raise ConfigError("drives.right_axis",
                              f"node {d.right_node_id} axis {d.right_axis} is the left wheel's "
                              "too; give another node or axis")
        from firmware_io.cia402.busload import MAX_LOAD, cyclic_load, dc_link_every

        bitrate = cfg.can.bitrate or 1_000_000
        # the DC link voltage: a TPDO of its own per one-axis node, SDO for a
        # dual-channel node (its four TPDOs carry the two axes)
        one_node = d.left_node_id == d.right_node_id
        every = dc_link_every(d.health_poll_period_s, cfg.loop.rate_hz)
        load = cyclic_load(cfg.loop.rate_hz, bitrate, d.torque_offset,
                           sync=d.sync_producer,
                           nodes=len({d.left_node_id, d.right_node_id}),
                           dc_link_tpdo_nodes=0 if one_node or not every else 2,
                           dc_link_every=max(1, every),
                           dc_link_sdo_nodes=1 if one_node and every else 0,
                           dc_link_sdo_period_s=d.health_poll_period_s)
        if load.worst > MAX_LOAD:
            raise ConfigError("loop.rate_hz",
                              f"{cfg.loop.rate_hz:g} Hz with two CiA 402 axes needs "
                              f"{load.worst * 100:.0f} % of a {bitrate / 1e6:g} Mbit/s bus "
                              f"(worst-case bit stuffing; {load.nominal * 100:.0f} % without); "
                              f"more than {MAX_LOAD * 100:.0f} % is refused: lower the rate "
                              "(500 Hz) or raise can.bitrate")
    else:
        for key, nid in (("drives.left_node_id", d.left_node_id),
                         ("drives.right_node_id", d.right_node_id)):
            if nid > 63:
                raise ConfigError(key, f"{nid} is not an ODrive node id: must be in [0, 63] "
                                  "(CANopen node ids [1, 127] need protocol = \"cia402\")")
        if d.left_node_id == d.right_node_id:
            raise ConfigError("drives.right_node_id",
                              f"{d.right_node_id} must differ from drives.left_node_id")
    # Whether the CPUs exist is checked when applied (one warning, runs anyway).
    for c in cfg.loop.cpu_affinity:
        if not 0 <= c < 1024:
            raise ConfigError("loop.cpu_affinity", f"CPU {c} must be in [0, 1023]")
    dims = cfg.rbf.dims
    if not dims or len(set(dims)) != len(dims) or any(not 0 <= x < 8 for x in dims):
        raise ConfigError("rbf.dims", f"{dims!r} must be distinct indices in [0, 7]")
    if cfg.rbf.levels ** len(dims) > 128:
        raise ConfigError("rbf.levels", f"{cfg.rbf.levels}^{len(dims)} nodes exceed the 128 "
                          "the core holds; fewer levels or dims")
    try:
        cfg.gain_ranges()
    except ValueError as exc:
        raise ConfigError("controller.gain_ranges", str(exc)) from None
    try:
        g = cfg.gains()
    except ValueError as exc:
        raise ConfigError("controller.gains", str(exc)) from None
    try:
        cfg.compensation_params()
    except ValueError as exc:
        raise ConfigError("compensation", str(exc)) from None
    if cfg.controller.kind in ("nn", "nn-norobust", "nn-residual") and 0 < g.w_max and \
            cfg.limits.weight_norm_max <= g.w_max:
        raise ConfigError(
            "limits.weight_norm_max",
            f"{cfg.limits.weight_norm_max:g} must exceed controller.gains.w_max = {g.w_max:g} "
            "(the projection bound), or the fault fires in normal operation")
    if cfg.drives.watchdog_timeout_s * cfg.loop.rate_hz < 5:
        raise ConfigError(
            "drives.watchdog_timeout_s",
            f"{cfg.drives.watchdog_timeout_s:g} s is under 5 loop periods at "
            f"{cfg.loop.rate_hz:g} Hz; a normal jitter would trip it")
    st = cfg.stop
    if st.decel_min_mps2 > st.decel_max_mps2:
        raise ConfigError("stop.decel_min_mps2",
                          f"{st.decel_min_mps2:g} m/s^2 must not exceed stop.decel_max_mps2 = "
                          f"{st.decel_max_mps2:g} m/s^2")
    if st.max_duration_s < cfg.limits.stop_settle_s:
        raise ConfigError("stop.max_duration_s",
                          f"{st.max_duration_s:g} s is shorter than limits.stop_settle_s = "
                          f"{cfg.limits.stop_settle_s:g} s: no stop could ever settle")
    try:
        cfg.motion_limits()
    except ValueError as exc:
        raise ConfigError("limits", str(exc)) from None
    try:
        cfg.rbf_layout()
    except ValueError as exc:
        raise ConfigError("rbf", str(exc)) from None


def from_dict(doc: Mapping[str, Any], source: str = "<dict>") -> Config:
    """Validate a parsed TOML document; raises ConfigError."""
    types = _section_types()
    sections: dict[str, Any] = {}
    for name, table in doc.items():
        if name not in types:
            raise ConfigError(name, f"unknown section; known sections: {', '.join(types)}")
        sections[name] = _build_section(name, types[name], table)
    cfg = Config(**sections, source=source)
    _cross_checks(cfg)
    return cfg


MAX_CONFIG_BYTES = 1 << 20


def load(path: str | os.PathLike[str] = DEFAULT_CONFIG_PATH) -> Config:
    """Read and validate a TOML file; raises ConfigError (message names key and value)."""
    from slipd.safeio import UnsafeFileError, read_bounded

    p = Path(path)
    try:  # bounded, non-blocking, regular files only: /dev/zero or a FIFO is an error
        raw = read_bounded(p, MAX_CONFIG_BYTES, "config file")
    except UnsafeFileError as exc:
        raise ConfigError("", str(exc)) from None
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("", f"{p} is not valid TOML: {exc}") from None
    return from_dict(doc, source=str(p))


def replace(cfg: Config, **sections: Mapping[str, Any]) -> Config:
    """A copy of `cfg` with some keys of some sections changed, validated again
    (tests and tools: ``replace(cfg, loop={"rate_hz": 500})``)."""
    doc = cfg.as_dict()
    for name, values in sections.items():
        doc.setdefault(name, {}).update(values)
    doc = {k: {kk: vv for kk, vv in v.items() if vv is not None} for k, v in doc.items()}
    return from_dict(doc, source=cfg.source)


__all__ = [
    "DEFAULT_CONFIG_PATH",
    "DEFAULT_GAINS",
    "RUNTIME_DIR_PLACEHOLDER",
    "Config",
    "ConfigError",
    "CompensationConfig",
    "StopConfig",
    "ensure_runtime_dir",
    "expand_path",
    "from_dict",
    "load",
    "replace",
    "resolve_can",
    "runtime_dir",
]
