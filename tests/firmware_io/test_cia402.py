"""The CiA 402 client (firmware_io.cia402) held to the specifications and to
canopen's own objects, then against the virtual CiA 402 node in process, in
lockstep (one SimClock; frames delivered by polling, nothing sleeps).

Spec values are written out here from CiA 301 / CiA 402-2, not imported
from the module under test: COB-IDs, controlword commands, the
statusword's state coding, EMCY classes, PDO mapping entries, SDO framing.
"""

from __future__ import annotations

import struct
import uuid
from pathlib import Path

import can
import pytest
from canopen.emcy import EmcyError
from canopen.profiles.p402 import BaseNode402

from firmware_io.cia402 import codec
from firmware_io.cia402.busload import cyclic_load, frame_bits
from firmware_io.cia402.client import Cia402Axis, Cia402ConfigError, Cia402Node, Cia402Settings
from firmware_io.cia402.codec import DriveState
from firmware_io.cia402.network import Cia402Network
from firmware_io.cia402.od import SHIPPED_EDS, EdsError
from firmware_io.clock import SimClock
from firmware_io.poller import BusPoller
from hil.cia402 import VirtualCia402Node

# CiA 402-2 "state coding" (bits 0-3, 5, 6 of the statusword): (mask, value)
SPEC_STATES = {
    "not ready to switch on": (0x4F, 0x00),
    "switch on disabled": (0x4F, 0x40),
    "ready to switch on": (0x6F, 0x21),
    "switched on": (0x6F, 0x23),
    "operation enabled": (0x6F, 0x27),
    "quick stop active": (0x6F, 0x07),
    "fault reaction active": (0x4F, 0x0F),
    "fault": (0x4F, 0x08),
}


def test_controlword_commands_are_the_profiles():
    assert (codec.CW_SHUTDOWN, codec.CW_SWITCH_ON, codec.CW_ENABLE_OPERATION,
            codec.CW_QUICK_STOP, codec.CW_DISABLE_VOLTAGE, codec.CW_FAULT_RESET) == \
        (0x06, 0x07, 0x0F, 0x02, 0x00, 0x80)
    assert (BaseNode402.CW_SHUTDOWN if hasattr(BaseNode402, "CW_SHUTDOWN") else 0x06) == 0x06


def test_statusword_state_coding_matches_the_table_and_canopen():
    from canopen.profiles.p402 import State402

    for word in range(0x10000):
        mine = codec.drive_state(word)
        spec = next((name for name, (m, v) in SPEC_STATES.items() if word & m == v), None)
        theirs = next((name.lower() for name, (m, v) in State402.SW_MASK.items()
                       if word & m == v), None)
        assert (mine.value if mine else None) == spec == theirs, hex(word)
    assert codec.drive_state(0x0001) is None  # no state codes "ready" without bit 5


def test_next_command_walks_the_state_machine():
    up = [(DriveState.SWITCH_ON_DISABLED, 0x06), (DriveState.READY_TO_SWITCH_ON, 0x07),
          (DriveState.SWITCHED_ON, 0x0F), (DriveState.OPERATION_ENABLED, 0x0F)]
    for state, cw in up:
        assert codec.next_command(state, True) == cw
    assert codec.next_command(DriveState.OPERATION_ENABLED, False) == 0x06  # transition 8


def test_emcy_classes_match_cia301_and_canopen():
    for code in (0x0000, 0x1000, 0x2310, 0x3220, 0x4310, 0x5000, 0x6100, 0x7000, 0x8130,
                 0x8611, 0x9000, 0xF001, 0xFF42):
        assert codec.emcy_class(code) == EmcyError(code, 0, b"", 0.0).get_desc().lower() \
            .replace("error reset / no error", "error reset or no error")
    assert codec.describe_emcy(0x2310, 0x03) == \
        "EMCY 0x2310 (current: continuous over-current), error register 0x03"
    # CiA 402 codes under a CiA 301 class canopen's table leaves unnamed
    assert codec.describe_emcy(0x7121).startswith("EMCY 0x7121 (additional modules: motor blocked)")


def test_abort_codes_say_what_cia301_says():
    assert codec.describe_abort(0x06040041) == \
        "SDO abort 0x06040041 (object cannot be mapped to the PDO)"
    assert "0x12345678 (unknown abort code)" in codec.describe_abort(0x12345678)


def test_frame_bits_and_the_bus_budget():
    # an 8-byte frame: 111 bits nominal, 135 with worst-case stuffing (111-135 us at 1 Mbit/s)
    assert (frame_bits(8, worst=False), frame_bits(8)) == (111, 135)
    assert (frame_bits(0, worst=False), frame_bits(0)) == (47, 55)
    one_k = cyclic_load(1000.0, 1_000_000)
    assert 0.60 <= one_k.nominal <= one_k.worst <= 0.80  # the 60-80 %
    assert cyclic_load(500.0, 1_000_000).worst < 0.40
    assert cyclic_load(2000.0, 1_000_000).worst > 0.90
    assert cyclic_load(1000.0, 500_000).worst > 0.90


# -- in process: host client and virtual node on one virtual bus, lockstep ------------

class Pair:
    """A virtual node and the host's client on one in-process bus; every
    frame seen is captured. ``cycle()``: the node takes its frames, the
    plant 'steps', the node ticks, the host takes its frames; then the
    host's RPDOs and SYNC go out."""

    def __init__(self, node_id: int = 3, axes: int = 1, *, eds: str | Path | None = None,
                 modes: int | None = None, host_node: int | None = None,
                 drive_unit: str | int = "increments_per_s", dc_link_every: int = 0,
                 dc_link_required: bool = False, **settings) -> None:
        ch = f"cia-{uuid.uuid4().hex[:10]}"
        self.clock = SimClock()
        self.robot_bus = can.Bus(interface="virtual", channel=ch)
        self.host_bus = can.Bus(interface="virtual", channel=ch)
        self.tap = can.Bus(interface="virtual", channel=ch)
        self.vnode = VirtualCia402Node(self.robot_bus, node_id, axes=axes, clock=self.clock,
                                       supported_modes=modes, velocity_unit=drive_unit)
        self.rpoll = BusPoller(self.robot_bus, [self.vnode.network.listeners[0]],
                               use_batch=False)
        self.vnode.start(threaded=False)
        self.hpoll = BusPoller(self.host_bus, use_batch=False)
        self.net = Cia402Network(self.host_bus, clock=self.clock, deliver=self.deliver)
        self.hpoll.add_listener(self.net.listener)
        self.node = Cia402Node(self.net, host_node or node_id, eds, axes, self.clock)
        self.axes = [Cia402Axis(self.node, a, 20.0, 0.0625, clock=self.clock,
                                settings=Cia402Settings(**{"max_torque_nm": 1.0, **settings}))
                     for a in range(axes)]
        self.node.plan_dc_link(list(range(axes)), dc_link_every, 0.1, dc_link_required)
        self.frames: list[can.Message] = []

    def deliver(self) -> None:
        self.rpoll.poll()
        self.hpoll.poll()

    def captured(self) -> list[can.Message]:
        while (m := self.tap.recv(0.0)) is not None:
            self.frames.append(m)
        return self.frames

    def cycle(self, torque_nm: float = 0.0, n: int = 1) -> None:
        for _ in range(n):
            self.clock.advance_ns(1_000_000)
            self.rpoll.poll()
            for a in range(self.vnode.axes_n):
                self.vnode.set_feedback(a, 0.5, 1.0)
            self.vnode.tick(self.clock())
            self.hpoll.poll()
            for ax in self.axes:
                ax.set_wheel_torque(torque_nm)
            self.net.end_cycle()

    def close(self) -> None:
        for b in (self.robot_bus, self.host_bus, self.tap):
            b.shutdown()


@pytest.fixture
def pair():
    made: list[Pair] = []

    def make(*args, **kwargs) -> Pair:
        p = Pair(*args, **kwargs)
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()


def _sdo_writes(frames: list[can.Message], node_id: int) -> dict[tuple[int, int], int]:
    """Expedited SDO downloads (CiA 301: ccs 1, e = s = 1) to ``node_id``."""
    out = {}
    for m in frames:
        if m.arbitration_id == 0x600 + node_id and m.data[0] & 0xE3 == 0x23:
            n = 4 - ((m.data[0] >> 2) & 3)
            index, sub = struct.unpack_from("<HB", m.data, 1)
            out[(index, sub)] = int.from_bytes(m.data[4:4 + n], "little")
    return out


def test_start_up_and_cyclic_frames_are_cia301s(pair):
    p = pair(node_id=3)
    ax = p.axes[0]
    ax.configure()
    assert ax.mode is codec.OpMode.CYCLIC_SYNC_TORQUE and ax.rated_torque_nm == 0.5
    ax.arm()
    p.cycle(n=6)
    p.cycle(4.0, n=3)
    frames = p.captured()
    ids = {m.arbitration_id for m in frames}
    # NMT (0x000): enter pre-operational (0x80), then start (0x01), for node 3
    nmt = [bytes(m.data) for m in frames if m.arbitration_id == 0x000]
    assert nmt[0] == bytes([0x80, 3]) and nmt[-1] == bytes([0x01, 3])
    assert {0x603, 0x583, 0x203, 0x183, 0x283, 0x080, 0x703} <= ids
    assert all(len(m.data) == 0 for m in frames if m.arbitration_id == 0x080)  # SYNC
    writes = _sdo_writes(frames, 3)
    # PDO mapping entries: index << 16 | sub << 8 | bit length (CiA 301)
    assert writes[(0x1600, 1)] == 0x60400010 and writes[(0x1600, 2)] == 0x60710010
    assert writes[(0x1600, 0)] == 2
    assert (writes[(0x1A00, 1)], writes[(0x1A00, 2)], writes[(0x1A00, 3)]) == \
        (0x60410010, 0x606C0020, 0x60770010)
    assert (writes[(0x1A01, 1)], writes[(0x1A01, 2)]) == (0x60640020, 0x60610008)
    assert writes[(0x1400, 2)] == 1 and writes[(0x1800, 2)] == 1  # synchronous, every SYNC
    assert writes[(0x6060, 0)] == 10 and writes[(0x6072, 0)] == 2000  # 1 N m of 0.5 rated
    assert writes[(0x605E, 0)] == 2 and writes[(0x605A, 0)] == 2
    assert writes[(0x60C2, 1)] == 1 and writes[(0x60C2, 2)] == 0xFD  # 1 x 10^-3 s
    assert writes[(0x1006, 0)] == 1000 and writes[(0x1017, 0)] == 100
    assert writes[(0x1016, 1)] == (0x7F << 16) | 200
    # the arming walk on the wire: shutdown, switch on, enable operation
    cws = [struct.unpack_from("<H", m.data)[0] for m in frames if m.arbitration_id == 0x203]
    # (0x00, disable voltage, until the first statusword says where the drive is)
    walk = [cw for cw in cws if cw]
    assert cws[0] == 0x00 and walk[:4] == [0x06, 0x07, 0x0F, 0x0F]
    assert p.vnode.state().drive_state is DriveState.OPERATION_ENABLED
    # 4 N m at the wheel, 20:1, 0.5 N m rated: 400 per mille of rated torque
    last = bytes(next(m for m in reversed(frames) if m.arbitration_id == 0x203).data)
    assert last == struct.pack("<Hh", 0x0F, 400)
    # ... which is what canopen's own PDO map makes of the same values
    m = p.node.node.rpdo[1]
    m["Controlword"].raw = 0x0F
    m["Target torque"].raw = 400
    assert bytes(m.data) == last
    s = ax.snapshot()
    assert s.status.value == "armed" and abs(s.torque_estimate_nm - 4.0) < 1e-9
    assert abs(s.motor_vel_rev_s - 1.0) < 1e-9 and s.ages["heartbeat"] == 0.0
    # one decode path: the axis on no pair reads its own core link, which the
    # network's listener feeds; nothing in Python takes its TPDOs
    link, feed = ax._link, ax._feed
    assert type(link).__name__ == "Cia402Link" and link.cyclic_frames > 0
    for cob in ax.tpdo_cobs:
        assert p.net.network.subscribers[cob] == [feed._on_frame]
    # the host's heartbeat (0x700 + 127, operational 0x05) every 50 ms
    p.cycle(4.0, n=100)
    hbs = [bytes(m.data) for m in p.captured() if m.arbitration_id == 0x77F]
    assert len(hbs) == 2 and set(hbs) == {b"\x05"}


def test_a_dual_channel_node_maps_its_second_axis_at_0x6800(pair):
    p = pair(node_id=5, axes=2)
    for ax in p.axes:
        ax.configure()
        ax.arm()
    p.cycle(n=6)
    p.cycle(2.0, n=2)
    writes = _sdo_writes(p.captured(), 5)
    assert writes[(0x1601, 1)] == 0x68400010 and writes[(0x1601, 2)] == 0x68710010
    assert writes[(0x6860, 0)] == 10
    ids = {m.arbitration_id for m in p.frames}
    assert {0x205, 0x305, 0x185, 0x285, 0x385, 0x485} <= ids
    assert all(p.vnode.state(a).drive_state is DriveState.OPERATION_ENABLED for a in (0, 1))
    assert [p.vnode.state(a).target_permille for a in (0, 1)] == [200, 200]


def test_a_node_that_does_not_answer(pair):
    p = pair(node_id=3, host_node=9)  # nobody is node 9
    with pytest.raises(Cia402ConfigError, match=r"node 9 did not answer \(SDO read of 0x1000 "
                                                r"device type: No SDO response received\)"):
        p.axes[0].configure()
    assert p.axes[0].arm_problem().startswith("node 9 did not answer")


def test_an_eds_lacking_a_required_object(pair, tmp_path):
    text = SHIPPED_EDS[1].read_text()
    start = text.index("[6071]")
    end = text.index("[", start + 1)
    bad = tmp_path / "no-target-torque.eds"
    bad.write_text(text[:start] + text[end:])
    with pytest.raises(EdsError, match=r"lacks what slipd needs for node 3 axis 0: "
                                       r"0x6071 target torque"):
        pair(node_id=3, eds=bad)


def test_a_refused_pdo_mapping_names_the_abort_code(pair):
    p = pair(node_id=3)
    p.vnode.refuse_mapping = True
    with pytest.raises(Cia402ConfigError, match=r"node 3 refused the RPDO 1 mapping "
                                                r"\(0x6040, 0x6071\): SDO abort 0x06040041 "
                                                r"\(object cannot be mapped to the PDO\)"):
        p.axes[0].configure()


def test_a_drive_without_torque_modes_is_refused(pair):
    p = pair(node_id=3, modes=0x0181)  # pp, csp, csv
    with pytest.raises(Cia402ConfigError, match=r"offers no torque mode: supported drive modes "
                                                r"0x00000181 \(profile_position, "
                                                r"cyclic_sync_position, cyclic_sync_velocity\)"):
        p.axes[0].configure()


def test_profile_torque_where_the_drive_lacks_cst(pair):
    p = pair(node_id=3, modes=0x0008)
    ax = p.axes[0]
    ax.configure()
    assert ax.mode is codec.OpMode.PROFILE_TORQUE
    ax.arm()
    p.cycle(n=6)
    p.cycle(4.0, n=2)
    assert p.vnode.state().mode == 4 and p.vnode.state().target_permille == 400


def test_sdo_abort_on_a_bad_value_is_reported(pair):
    p = pair(node_id=3)
    ax = p.axes[0]
    p.vnode._set(0x6076, 0)  # a drive reporting no rated torque
    with pytest.raises(Cia402ConfigError, match="motor rated torque 0x6076 is 0 mN m"):
        ax.configure()


def test_faults_judged_from_the_drives_frames(pair):
    p = pair(node_id=3)
    ax = p.axes[0]
    ax.configure()
    ax.arm()
    p.cycle(n=6)
    assert ax.fault() is None
    # a statusword with no state coding (0x0001)
    p.vnode.force_statusword(0, 0x0001)
    p.cycle()
    code, text = ax.fault()
    assert code == 61 and "0x0001 (undefined state coding)" in text
    # ... and the client answered it with disable voltage: no torque
    assert ax.controlword == 0x00 and p.vnode.state().target_permille == 0
    p.vnode.force_statusword(0, None)
    ax.arm()
    p.cycle(n=6)
    assert ax.fault() is None
    # EMCY: decoded, latched until clear_faults
    p.vnode.send_emcy(0x4310, 0x09)
    p.cycle()
    code, text = ax.fault()
    assert code == 22 and "EMCY 0x4310 (temperature: excess temperature drive)" in text
    # an EMCY storm (20 in one second)
    p.vnode.emcy_storm(25)
    p.cycle()
    assert ax.fault()[0] == 60 and "EMCY storm, 26 EMCY frames within 1 s" in ax.fault()[1]
    ax.clear_faults()
    p.cycle()
    assert ax.fault() is None
    # the drive stops answering the SYNCs: fault once the limit (3) is passed
    # (asked here after the cycle's SYNC went out, which counts as one)
    p.vnode.set_silent(True)
    p.cycle(n=2)
    assert ax.fault() is None and ax.syncs_unanswered == 3
    p.cycle()
    assert ax.fault()[0] == 27
    p.vnode.set_silent(False)
    p.cycle()
    assert ax.fault() is None


def test_torque_is_zero_unless_operation_is_enabled(pair):
    p = pair(node_id=3)
    ax = p.axes[0]
    ax.configure()
    ax.arm()
    p.cycle(5.0, n=2)  # still walking up the state machine
    rpdos = [bytes(m.data) for m in p.captured() if m.arbitration_id == 0x203]
    assert all(struct.unpack("<Hh", d)[1] == 0 for d in rpdos)
    p.cycle(5.0, n=5)
    ax.disarm()
    p.cycle(5.0, n=2)  # disarmed: shutdown, torque 0, whatever is asked
    last = bytes(next(m for m in reversed(p.captured()) if m.arbitration_id == 0x203).data)
    assert last == struct.pack("<Hh", 0x06, 0)
    assert p.vnode.state().drive_state is DriveState.READY_TO_SWITCH_ON
    assert p.vnode.state().torque_command_nm == 0.0


# -- velocity units: SI unit velocity 0x60A9 ---------------------------------------------
# CiA 402-2 / ETG.6010 SI unit encoding, written out from the published tables
# (Nanotec "60A9h SI Unit Velocity": bits 24-31 the power of ten, 16-23 the
# position unit, 8-15 the time unit, preset 00B44700h = rpm; Synapticon
# SOMANET 0x60A9: 1, 0.1, 0.01, 0.001 rpm = 0x00B44700, 0xFFB44700,
# 0xFEB44700, 0xFDB44700): revolution 0xB4, minute 0x47.
SPEC_RPM = {"rpm": 0x00B44700, "0.1rpm": 0xFFB44700, "0.01rpm": 0xFEB44700,
            "0.001rpm": 0xFDB44700}


def _sdo_uploads(frames: list[can.Message], node_id: int) -> list[int]:
    """Indices of SDO upload requests (CiA 301: ccs 2, first byte 0x40)."""
    return [struct.unpack_from("<H", m.data, 1)[0] for m in frames
            if m.arbitration_id == 0x600 + node_id and m.data[0] == 0x40]


def test_si_unit_velocity_codes_are_the_published_ones():
    assert codec.VELOCITY_UNIT_CODES == SPEC_RPM
    for name, code in SPEC_RPM.items():
        assert code >> 16 & 0xFF == 0xB4 and code >> 8 & 0xFF == 0x47 and code & 0xFF == 0
        prefix = code >> 24
        prefix = prefix - 256 if prefix > 127 else prefix
        assert codec.velocity_unit_name(code) == name
        # one unit of 0x606C in motor rev/s: 10^prefix rev per minute
        assert codec.rev_s_per_unit(name, 8192) == pytest.approx(10.0 ** prefix / 60.0)
    assert codec.rev_s_per_unit("increments_per_s", 4096) == 1 / 4096
    # mm/s (0xFD010300: milli, metre / second), rev/s and a non-zero reserved byte
    for code in (0xFD010300, 0x00B40300, 0x00B44701, 0xFCB44700):
        assert codec.velocity_unit_name(code) is None
    assert codec.describe_si_unit(0xFDB44700) == "0xFDB44700 (0.001 rpm)"
    assert codec.describe_si_unit(0xFD010300) == \
        "0xFD010300 (prefix 10^-3, unit 0x01 / 0x03, reserved 0x00)"


@pytest.mark.parametrize(("drive_unit", "host_unit", "raw"), [
    ("increments_per_s", "increments_per_s", 8192),   # 1 rev/s at 8192 counts/rev
    ("rpm", "rpm", 60),
    ("0.1rpm", "0.1rpm", 600),
    ("0.001rpm", "0.001rpm", 60_000),
    ("0.01rpm", "from_drive", 6_000),
])
def test_velocity_actual_value_in_the_drives_unit(pair, drive_unit, host_unit, raw):
    """The virtual drive turns at 1 motor rev/s: 0x606C on the wire is that
    in its unit, and the host's wheel speed is 1 rev/s / 20 whatever the unit."""
    p = pair(node_id=3, drive_unit=drive_unit, velocity_unit=host_unit)
    ax = p.axes[0]
    ax.configure()
    assert ax.velocity_unit == (drive_unit if host_unit == "from_drive" else host_unit)
    assert 0x60A9 in _sdo_uploads(p.captured(), 3)  # read at configuration, over SDO
    p.cycle(n=3)
    tpdo = next(m for m in reversed(p.captured()) if m.arbitration_id == 0x183)
    assert struct.unpack("<Hih", tpdo.data)[1] == raw
    s = ax.snapshot()
    assert s.motor_vel_rev_s == pytest.approx(1.0)
    assert s.wheel_speed_rad_s == pytest.approx(2 * 3.141592653589793 / 20.0)


@pytest.mark.parametrize(("drive_unit", "host_unit", "eds_without", "words"), [
    ("increments_per_s", "from_drive", False,
     r"node 3: velocity_unit = from_drive, but reading 0x60A9 SI unit velocity: SDO abort "
     r"0x06020000 \(object does not exist in the object dictionary\); set \[drives\] "
     r"velocity_unit to the unit of 0x606C"),
    ("rpm", "from_drive", True,
     r"node 3: velocity_unit = from_drive, but the EDS no-si-unit.eds has no 0x60A9"),
    (0xFD010300, "from_drive", False,
     r"node 3: SI unit velocity 0x60A9 is 0xFD010300 \(prefix 10\^-3, unit 0x01 / 0x03, "
     r"reserved 0x00\), not an encoding slipd knows \(rpm 0x00B44700, 0.1rpm 0xFFB44700"),
    ("rpm", "increments_per_s", False,
     r"node 3: \[drives\] velocity_unit = increments_per_s, but the drive's SI unit velocity "
     r"0x60A9 is 0x00B44700 \(rpm\): its velocity 0x606C is in rpm; set velocity_unit = "
     r"\"rpm\" or \"from_drive\""),
    ("0.001rpm", "rpm", False, r"velocity_unit = rpm, but .* 0xFDB44700 \(0.001 rpm\)"),
])
def test_a_velocity_unit_slipd_cannot_trust_is_refused_before_any_write(
        pair, tmp_path, drive_unit, host_unit, eds_without, words):
    eds = None
    if eds_without:
        text = SHIPPED_EDS[1].read_text()
        start = text.index("[60A9]")
        eds = tmp_path / "no-si-unit.eds"
        eds.write_text(text[:start] + text[text.index("[", start + 1):])
    p = pair(node_id=3, eds=eds, drive_unit=drive_unit, velocity_unit=host_unit)
    ax = p.axes[0]
    with pytest.raises(Cia402ConfigError, match=words) as exc:
        ax.configure()
    assert "\n" not in str(exc.value)
    frames = p.captured()
    assert _sdo_writes(frames, 3) == {}  # nothing written
    assert not any(m.arbitration_id == 0x000 and m.data[0] == 0x01 for m in frames)  # no start
    assert ax.arm_problem() == str(exc.value) and not p.node.configured


def test_an_unknown_si_unit_with_a_configured_unit_is_said_once(pair):
    p = pair(node_id=3, drive_unit=0x00B40300)  # rev/s: not one slipd knows
    ax = p.axes[0]
    ax.configure()
    assert ax.warnings == ["node 3: SI unit velocity 0x60A9 is 0x00B40300 (prefix 10^0, unit "
                           "0xB4 / 0x03, reserved 0x00), which slipd does not know; 0x606C "
                           "taken in increments_per_s as configured"]


# -- profile torque: the torque slope 0x6087 ----------------------------------------------
# CiA 402-2 0x6087 torque slope: UNSIGNED32, per mille of the rated torque per
# second (Beckhoff AMP8000 "6087 Torque/force slope": 0 turns the ramp off).

def test_profile_torque_sets_the_torque_slope_and_the_drive_ramps_at_it(pair):
    # the daemon's 400 N m/s at the wheel through 20:1 is 20 N m/s at the motor:
    # 20 / 0.5 N m rated = 40 rated torques per second = 40000 per mille/s
    p = pair(node_id=3, modes=0x0008, torque_rate_nm_per_s=20.0)
    p.vnode._set(0x6087, 1000)  # a slow ramp a commissioning tool left behind
    ax = p.axes[0]
    ax.configure()
    assert ax.mode is codec.OpMode.PROFILE_TORQUE and ax.torque_slope == 40_000
    assert _sdo_writes(p.captured(), 3)[(0x6087, 0)] == 40_000
    assert p.vnode.cached_int(0x6087) == 40_000
    ax.arm()
    p.cycle(n=6)
    assert p.vnode.state().drive_state is DriveState.OPERATION_ENABLED
    # a 6 N m step at the wheel = 0.3 N m motor = 600 per mille: 40 per mille per
    # 1 ms SYNC, so 0.02 N m more each cycle, there after 15 cycles
    got = []
    for _ in range(18):
        p.cycle(6.0)
        got.append(p.vnode.torque_command(0))
    assert p.vnode.state().target_permille == 600
    steps = [b - a for a, b in zip([0.0, *got[:-1]], got, strict=True)]
    assert all(abs(d - 0.02) < 1e-9 for d in steps[1:15]), steps
    assert got[-1] == pytest.approx(0.3) and got[-2] == pytest.approx(0.3)


def test_cyclic_synchronous_torque_leaves_the_slope_alone(pair):
    p = pair(node_id=3)
    p.axes[0].configure()
    assert p.axes[0].mode is codec.OpMode.CYCLIC_SYNC_TORQUE and p.axes[0].torque_slope is None
    assert (0x6087, 0) not in _sdo_writes(p.captured(), 3)
    p.axes[0].arm()
    p.cycle(n=6)
    p.cycle(6.0, n=2)
    assert p.vnode.torque_command(0) == pytest.approx(0.3)  # at once


def test_a_refused_torque_slope_names_the_abort_and_starts_nothing(pair):
    p = pair(node_id=3, modes=0x0008)
    p.vnode.refuse_write[0x6087] = 0x06090031
    with pytest.raises(Cia402ConfigError, match=r"node 3: writing 0x6087 torque slope \[per "
                                                r"mille of rated torque per s\] = 40000: SDO "
                                                r"abort 0x06090031 \(value of parameter "
                                                r"written too high\)"):
        p.axes[0].configure()
    assert not p.node.configured
    assert not any(m.arbitration_id == 0x000 and m.data[0] == 0x01 for m in p.captured())


def test_torque_slope_figures():
    from firmware_io.cia402.client import torque_slope

    assert torque_slope(20.0, 0.5) == 40_000
    assert torque_slope(1e-9, 10.0) == 1           # never 0: that would turn the ramp off
    assert torque_slope(1e9, 1e-3) == 0xFFFFFFFF   # UNSIGNED32
    with pytest.raises(ValueError):
        torque_slope(0.0, 0.5)


# -- DC link circuit voltage 0x6079 --------------------------------------------------------
# CiA 402-2: UNSIGNED32 in mV, read only, TPDO-mappable (a device object:
# Beckhoff AX8000 "6079 DC link circuit voltage (Device)"); CiA 301: TPDO 3's
# predefined COB-ID 0x380 + node id, transmission type n (1-240) = every n-th SYNC.

def test_the_dc_link_voltage_rides_a_low_rate_tpdo_of_its_own(pair):
    p = pair(node_id=3, dc_link_every=10)
    ax = p.axes[0]
    ax.configure()
    writes = _sdo_writes(p.captured(), 3)
    assert writes[(0x1A02, 1)] == 0x60790020 and writes[(0x1A02, 0)] == 1
    assert writes[(0x1802, 1)] == 0x383 and writes[(0x1802, 2)] == 10
    assert p.node.dc_link == (24.0, p.clock())  # read once at configuration (SDO)
    assert p.node.dc_link_source() == "TPDO 3 (0x383) every 10 SYNCs"
    ax.arm()
    p.cycle(n=31)  # (a SYNC reaches the node in the cycle after the one that sent it)
    health = [bytes(m.data) for m in p.captured() if m.arbitration_id == 0x383]
    assert len(health) == 3 and set(health) == {struct.pack("<I", 24000)}
    p.vnode.set_dc_link_voltage(19.5)
    p.cycle(n=10)
    assert p.node.dc_link[0] == 19.5 and p.node.dc_link[1] > p.clock() - 0.011
    # no voltage: 4.29 MV ("not available" on some drives) is ignored and counted
    p.vnode._set(0x6079, 0xFFFFFFFF)
    p.cycle(n=10)
    assert p.node.dc_link[0] == 19.5
    assert (p.node.dc_link_rejected, p.node.dc_link_rejected_mv) == (1, 0xFFFFFFFF)


def test_a_dual_channel_node_has_no_tpdo_to_spare_and_is_read_over_sdo(pair):
    p = pair(node_id=5, axes=2, dc_link_every=10)
    assert p.node.dc_link_tpdo is None and p.node.dc_link_by_sdo
    assert p.node.dc_link_source() == "SDO every 0.1 s (no free TPDO)"
    for ax in p.axes:
        ax.configure()
    writes = _sdo_writes(p.captured(), 5)
    assert 0x60790020 not in writes.values()  # mapped nowhere: TPDO 1-4 carry the axes
    p.vnode.set_dc_link_voltage(47.9)
    assert p.axes[0].read_dc_link() == pytest.approx(47.9) and p.node.dc_link[0] == 47.9
    p.vnode.set_dc_link_voltage(5000.0)
    with pytest.raises(Cia402ConfigError, match=r"node 5: DC link circuit voltage 0x6079 reads "
                                                r"5000000 mV, over 1000 V: not a voltage, "
                                                r"ignored"):
        p.axes[0].read_dc_link()
    assert p.node.dc_link[0] == 47.9


@pytest.mark.parametrize("lacking", ["eds", "drive"])
def test_a_node_without_0x6079_is_refused_only_when_undervoltage_is_checked(pair, tmp_path,
                                                                           lacking):
    eds = None
    if lacking == "eds":
        text = SHIPPED_EDS[1].read_text()
        start = text.index("[6079]")
        eds = tmp_path / "no-dc-link.eds"
        eds.write_text(text[:start] + text[text.index("[", start + 1):])
        why = r"EDS no-dc-link.eds has no 0x6079 DC link circuit voltage"
    else:
        why = (r"reading 0x6079 DC link circuit voltage: SDO abort 0x06020000 \(object does "
               r"not exist in the object dictionary\)")
    for required in (True, False):
        p = pair(node_id=3, eds=eds, dc_link_every=10, dc_link_required=required)
        if lacking == "drive":
            p.vnode.absent.add(0x6079)
        if required:
            with pytest.raises(Cia402ConfigError, match=f"node 3: {why}; drives."
                                                        r"undervoltage_fault_v cannot be checked"):
                p.axes[0].configure()
            assert _sdo_writes(p.captured(), 3) == {} and not p.node.configured
        else:
            p.axes[0].configure()
            assert p.node.configured and p.node.dc_link is None
            assert [w for w in p.axes[0].warnings if "0x6079" in w] == [
                f"node 3: {why.replace(chr(92), '')}: no bus voltage is reported for it"]
            assert p.node.dc_link_source().startswith("none")
            assert 0x60790020 not in _sdo_writes(p.captured(), 3).values()


def test_the_bus_budget_counts_the_dc_link_voltage():
    base = cyclic_load(1000.0, 1_000_000)
    tpdo = cyclic_load(1000.0, 1_000_000, dc_link_tpdo_nodes=2, dc_link_every=100)
    # a 4-byte frame: 79 bits, 95 with worst-case stuffing, 10 per second per node
    assert (tpdo.worst - base.worst) * 1e6 == pytest.approx(2 * 95 * 10)
    assert (tpdo.nominal - base.nominal) * 1e6 == pytest.approx(2 * 79 * 10)
    sdo = cyclic_load(1000.0, 1_000_000, nodes=1, dc_link_sdo_nodes=1, dc_link_sdo_period_s=0.1)
    base1 = cyclic_load(1000.0, 1_000_000, nodes=1)
    assert (sdo.worst - base1.worst) * 1e6 == pytest.approx(2 * 135 * 10)
    from firmware_io.cia402.busload import dc_link_every

    assert (dc_link_every(0.1, 1000.0), dc_link_every(1.0, 1000.0), dc_link_every(0.0, 1e3),
            dc_link_every(0.001, 500.0)) == (100, 240, 0, 1)


def test_a_quick_stop_option_that_coasts_is_said(pair):
    """0x605A = 0 (CiA 402-2: disable drive function): slipd's quick stop
    (estop, category 0 faults) would let the wheels coast; configured as
    asked, with a warning. The default (2) says nothing."""
    p = pair(quick_stop_option=0)
    p.axes[0].configure()
    assert p.vnode.cached_int(0x605A) == 0
    assert any("quick_stop_option = 0" in w and "coast" in w for w in p.axes[0].warnings)
    q = pair()
    q.axes[0].configure()
    assert not any("quick_stop_option" in w for w in q.axes[0].warnings)
