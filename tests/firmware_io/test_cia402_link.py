"""The core's CiA 402 link (slipd_core.Cia402Link) against canopen's own PDO
decoding and the virtual CiA 402 node: for the mapping slipd configures and
for a custom one (other objects, other orders, a 20-bit velocity and a 12-bit
statusword, a DC link
voltage, a dual-channel node's second axis), every TPDO the node sends
decodes in C++ to what canopen's ``pdo.Map`` makes of the same frame with
the same mapping, feedback comes out in SI units at the wheel, the RPDO is
the bytes canopen's map encodes, malformed frames are counted and dropped,
and every other frame is queued for Python."""

from __future__ import annotations

import math
import struct
import uuid
from collections.abc import Iterator

import can
import numpy as np
import pytest

from firmware_io.cia402 import codec
from firmware_io.cia402.client import Cia402Axis, Cia402Node, Cia402Settings
from firmware_io.cia402.link import Cia402WheelLink, link_for, pdo_entries
from firmware_io.cia402.network import Cia402Network
from firmware_io.clock import SimClock
from firmware_io.poller import BusPoller
from hil.cia402 import VirtualCia402Node
from slipd_core import FEEDBACK_COLUMNS, Cia402Link

GEAR, RADIUS, CPR = 20.0, 0.0625, 8192
COL = {n: i for i, n in enumerate(FEEDBACK_COLUMNS)}
# the link's object names -> its raw() keys
RAW_KEY = {"statusword": "statusword", "position": "position_counts", "velocity": "velocity",
           "torque": "torque_permille", "dc_link": "dc_link_mv", "mode_display": "mode_display"}


class Rig:
    """Virtual nodes and the host's network on one in-process bus; a tap
    sees every frame. ``cycle()``: the nodes take their frames and send
    their TPDOs, the host takes its frames (SDO answers), then a SYNC."""

    def __init__(self, nodes: dict[int, int]) -> None:
        ch = f"cia-link-{uuid.uuid4().hex[:10]}"
        self.clock = SimClock()
        self.buses = [can.Bus(interface="virtual", channel=ch) for _ in range(3)]
        robot_bus, host_bus, self.tap = self.buses
        self.vnodes = {nid: VirtualCia402Node(robot_bus, nid, axes=axes, clock=self.clock)
                       for nid, axes in nodes.items()}
        listeners = [v.network.listeners[0] for v in self.vnodes.values()]
        self.rpoll = BusPoller(robot_bus, listeners, use_batch=False)
        for v in self.vnodes.values():
            v.start(threaded=False)
        self.hpoll = BusPoller(host_bus, use_batch=False)
        self.net = Cia402Network(host_bus, clock=self.clock, deliver=self.deliver)
        self.hpoll.add_listener(self.net.listener)
        self.nodes = {nid: Cia402Node(self.net, nid, None, axes, self.clock)
                      for nid, axes in nodes.items()}

    def deliver(self) -> None:
        self.rpoll.poll()
        self.hpoll.poll()

    def frames(self) -> list[can.Message]:
        out = []
        while (m := self.tap.recv(0.0)) is not None:
            out.append(m)
        return out

    def cycle(self, feedback: dict[tuple[int, int], tuple[float, float]]) -> None:
        self.clock.advance_ns(1_000_000)
        self.rpoll.poll()
        for (nid, axis), (pos, vel) in feedback.items():
            self.vnodes[nid].set_feedback(axis, pos, vel)
        for v in self.vnodes.values():
            v.tick(self.clock())
        self.hpoll.poll()
        self.net.end_cycle()

    def close(self) -> None:
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def rig() -> Iterator[type[Rig]]:
    made: list[Rig] = []

    def make(nodes: dict[int, int]) -> Rig:
        r = Rig(nodes)
        made.append(r)
        return r

    yield make  # type: ignore[misc]
    for r in made:
        r.close()


def _feed(link: Cia402Link, m: can.Message, now: float) -> None:
    link.feed(m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_remote_frame,
              m.is_error_frame, now)


def _agree(link: Cia402Link, maps: dict[int, tuple[int, object]], frames: list[can.Message],
           now: float) -> int:
    """Feed each frame to the link and, for a TPDO, to canopen's map of it;
    every mapped object the link keeps must read as canopen reads it.
    Returns the TPDOs compared."""
    held = {cob: (wheel, entries) for wheel, cob, entries in link.tpdos()}
    compared = 0
    for m in frames:
        _feed(link, m, now)
        found = maps.get(m.arbitration_id)
        if found is None:
            continue
        wheel, pdo_map = found
        pdo_map.on_message(m.arbitration_id, bytes(m.data), now)  # canopen's own decoding
        raw = link.raw(wheel)
        for (index, _sub, _bits, _signed, obj), var in zip(held[m.arbitration_id][1],
                                                           pdo_map.map, strict=True):
            assert var.index == index
            if obj != "other":
                assert raw[RAW_KEY[obj]] == var.raw, (hex(m.arbitration_id), hex(index))
        compared += 1
    return compared


def _feedback(link: Cia402Link, now: float) -> np.ndarray:
    out = np.zeros((2, len(FEEDBACK_COLUMNS)))
    link.read(now, out)
    return out


def _si_agrees(row: np.ndarray, direction: int, pos_rev: float, vel_rev_s: float,
               per_unit: float) -> None:
    # within one position increment and one velocity unit of the plant's
    rim = direction * 2 * math.pi / GEAR * RADIUS
    assert abs(row[COL["position_m"]] - pos_rev * rim) <= abs(rim) / CPR
    assert abs(row[COL["rim_mps"]] - vel_rev_s * rim) <= per_unit * abs(rim)


FEEDBACK = [(0.5, 1.0), (-3.25, -12.5), (1234.0, 47.0), (-0.001, -0.02), (7.5, 0.0)]


def test_the_shipped_mapping_decodes_as_canopen_and_in_si_units(rig) -> None:
    r = rig({3: 1, 4: 1})
    s = Cia402Settings(max_torque_nm=1.0)
    left = Cia402Axis(r.nodes[3], 0, GEAR, RADIUS, settings=s, clock=r.clock)
    right = Cia402Axis(r.nodes[4], 0, GEAR, RADIUS, direction=-1, settings=s, clock=r.clock)
    for ax in (left, right):
        ax.configure()
    wl = link_for(left, right)
    assert isinstance(wl, Cia402WheelLink)
    link = wl.core
    r.hpoll.attach_link(link, r.clock)
    r.frames()
    # the mapping handed over is canopen's, as configured and read back
    maps = {}
    probe = Cia402Link(3, 4, 0, 0, (1, GEAR, RADIUS), (-1, GEAR, RADIUS))
    held = {c: tuple(e[:4] for e in es) for _, c, es in link.tpdos()}
    for wheel, ax in enumerate((left, right)):
        probe.set_units(wheel, CPR, 1.0 / CPR, ax.rated_torque_nm)
        for no in ax.tpdo_nos:
            m = ax.node.node.tpdo[no]
            maps[m.cob_id] = (wheel, m)
            assert held[m.cob_id] == tuple(pdo_entries(m))
            probe.add_tpdo(wheel, m.cob_id, pdo_entries(m))
    values = [COL[c] for c in ("position_m", "rim_mps", "torque_estimate_nm", "axis_state")]
    compared = 0
    for pos, vel in FEEDBACK:
        r.cycle({(3, 0): (pos, vel), (4, 0): (-pos, vel / 2)})
        r.cycle({(3, 0): (pos, vel), (4, 0): (-pos, vel / 2)})
        now = r.clock()
        compared += _agree(probe, maps, r.frames(), now)
        rows = _feedback(link, now)
        _si_agrees(rows[0], 1, pos, vel, 1.0 / CPR)
        _si_agrees(rows[1], -1, -pos, vel / 2, 1.0 / CPR)
        # the poller's path into the link and the frames fed one by one agree
        assert np.array_equal(rows[:, values], _feedback(probe, now)[:, values])
    # four TPDOs a SYNC, which the nodes answer in the cycle after it
    assert compared == 4 * (2 * len(FEEDBACK) - 1)
    assert link.malformed_frames == 0 and link.cyclic_frames > 0
    # the statusword the axis's state machine reads is the link's
    assert left.statusword == link.raw(0)["statusword"] and left.sw_at == r.clock()
    assert left.node.nmt_state == codec.NMT_OPERATIONAL and left.node.hb_at is not None


def test_the_rpdo_is_what_canopen_encodes_and_what_the_node_applies(rig) -> None:
    r = rig({3: 1, 4: 1})
    s = Cia402Settings(max_torque_nm=1.0)
    left = Cia402Axis(r.nodes[3], 0, GEAR, RADIUS, settings=s, clock=r.clock)
    right = Cia402Axis(r.nodes[4], 0, GEAR, RADIUS, direction=-1, settings=s, clock=r.clock)
    for ax in (left, right):
        ax.configure()
    wl = link_for(left, right)
    r.hpoll.attach_link(wl.core, r.clock)
    for ax in (left, right):
        ax.arm()
    for _ in range(8):
        r.cycle({})
        wl.write(0.0, 0.0)
    assert all(ax.state is codec.DriveState.OPERATION_ENABLED for ax in (left, right))
    r.frames()
    for tl, tr in ((4.0, -4.0), (0.123, 2.5), (-7.77, 0.0), (1e6, -1e6)):
        wl.write(tl, tr)
        sent = {m.arbitration_id: bytes(m.data) for m in r.frames()}
        for wheel, (ax, t) in enumerate(((left, tl), (right, tr))):
            m = ax.node.node.rpdo[ax.rpdo_no]
            permille = max(-32768, min(32767, round(ax.direction * t / GEAR /
                                                    ax.rated_torque_nm * 1000.0)))
            m["Controlword"].raw = codec.CW_ENABLE_OPERATION
            m["Target torque"].raw = permille
            assert sent[m.cob_id] == bytes(m.data)
            assert wl.core.target_permille[wheel] == permille
            assert ax.torque_command_nm == pytest.approx(permille * 1e-3 * ax.rated_torque_nm *
                                                         GEAR * ax.direction)
        r.cycle({})  # the SYNC after it, which the nodes act on in the next
        r.cycle({})
        if abs(wl.core.target_permille[0]) <= 2000:  # within max torque 0x6072
            assert r.vnodes[3].torque_command(0) == pytest.approx(
                wl.core.target_permille[0] * 1e-3 * left.rated_torque_nm)
    # disarmed: the controlword walks down, the torque is 0 whatever is asked
    left.disarm()
    wl.write(3.0, 3.0)
    sent = {m.arbitration_id: bytes(m.data) for m in r.frames()}
    assert struct.unpack("<Hh", sent[left.rpdo_cob]) == (codec.CW_SHUTDOWN, 0)
    with pytest.raises(ValueError, match="not finite"):
        wl.write(1.0, math.nan)
    wl.close()


def _map(node: Cia402Node, no: int, cob: int, objects: list[tuple[int, int | None]]) -> object:
    m = node.node.tpdo[no]
    m.clear()
    for index, length in objects:
        m.add_variable(index, 0, length)
    m.cob_id = cob
    m.trans_type = 1
    m.enabled = True
    m.save()
    return m


def test_a_custom_mapping_of_a_dual_channel_node_decodes_as_canopen(rig) -> None:
    r = rig({5: 2})
    node = r.nodes[5]
    r.net.nmt(5, "PRE-OPERATIONAL")
    # axis 0: position, a 20-bit velocity and a 12-bit statusword in one
    # frame, torque before the mode display in another; axis 1 (0x68xx):
    # torque, statusword, the node's DC link voltage; velocity before
    # position. (canopen decodes a field that is not byte-aligned only where
    # it ends within the object's own size from its first byte; these do.)
    maps = {
        0x185: (0, _map(node, 1, 0x185, [(0x6064, None), (0x606C, 20), (0x6041, 12)])),
        0x285: (0, _map(node, 2, 0x285, [(0x6077, None), (0x6061, None)])),
        0x385: (1, _map(node, 3, 0x385, [(0x6877, None), (0x6841, None), (0x6079, None)])),
        0x485: (1, _map(node, 4, 0x485, [(0x686C, None), (0x6864, None)])),
    }
    for _, m in maps.values():
        m.read()  # as the node holds it now
    r.net.nmt(5, "OPERATIONAL")
    link = Cia402Link(5, 5, 0, 1, (1, GEAR, RADIUS), (-1, GEAR, RADIUS))
    for cob, (wheel, m) in maps.items():
        link.add_tpdo(wheel, cob, pdo_entries(m))
        link.set_units(wheel, CPR, 1.0 / CPR, 0.5)
    objs = {c: tuple(e[4] for e in es) for _, c, es in link.tpdos()}
    assert objs[0x185] == ("position", "velocity", "statusword")
    assert objs[0x285] == ("torque", "mode_display")
    assert objs[0x385] == ("torque", "statusword", "dc_link")
    # the 20-bit velocity: values that need the sign of the 20-bit field
    compared = 0
    r.vnodes[5].set_dc_link_voltage(23.5)
    for pos, vel in FEEDBACK + [(-2.0, -60.0), (3.0, 63.0)]:
        r.cycle({(5, 0): (pos, vel), (5, 1): (-pos, -vel)})
        r.cycle({(5, 0): (pos, vel), (5, 1): (-pos, -vel)})
        now = r.clock()
        compared += _agree(link, maps, r.frames(), now)
        rows = _feedback(link, now)
        _si_agrees(rows[0], 1, pos, vel, 1.0 / CPR)
        _si_agrees(rows[1], -1, -pos, -vel, 1.0 / CPR)
    assert compared == 4 * (2 * (len(FEEDBACK) + 2) - 1)
    assert link.raw(1)["dc_link_mv"] == 23500
    assert link.raw(0)["nmt_state"] == link.raw(1)["nmt_state"] == codec.NMT_OPERATIONAL
    assert link.malformed_frames == 0


def test_malformed_frames_are_counted_and_dropped_the_rest_queued() -> None:
    link = Cia402Link(3, 4, 0, 0, (1, GEAR, RADIUS), (1, GEAR, RADIUS))
    sw_vel = [(0x6041, 0, 16, False), (0x606C, 0, 32, True)]
    link.add_tpdo(0, 0x183, sw_vel)
    link.add_tpdo(1, 0x184, sw_vel)
    link.set_units(0, CPR, 1.0 / CPR, 0.5)
    good = struct.pack("<Hi", 0x0627, 8192)
    assert link.consume(0x183, good, False, False, False, 1.0)
    before = link.raw(0)
    bad = [(0x183, good[:5]), (0x183, good + b"\x00"), (0x183, b""), (0x703, b""),
           (0x083, b"\x10\x43\x09"), (0x084, b"\x00" * 7)]
    for k, (cob, data) in enumerate(bad, start=1):
        assert link.consume(cob, data, False, False, False, 2.0)  # dropped, not queued
        assert link.malformed_frames == k and link.last_malformed_cmd == cob
    after = link.raw(0)
    assert {k: v for k, v in after.items() if k != "malformed"} == \
        {k: v for k, v in before.items() if k != "malformed"}
    assert after["malformed"] == 5 and link.raw(1)["malformed"] == 1
    # SDO answers, NMT, SYNC, other nodes' PDOs, RTRs: the supervisor's
    others = [(0x583, b"\x43\x00\x10\x00\x92\x01\x02\x00", False, False),
              (0x000, b"\x01\x00", False, False), (0x080, b"", False, False),
              (0x185, good, False, False), (0x183, b"", False, True),
              (0x183, good, True, False)]
    for cob, data, ext, rtr in others:
        link.feed(cob, data, ext, rtr, False, 3.0)
    assert link.queued == len(others) and link.malformed_frames == len(bad)
    got = link.take_frames()
    assert [(g[0], g[1]) for g in got] == [(c, d if not rtr else b"") for c, d, _, rtr in others]
    assert link.raw(0)["sw_at"] == 1.0  # nothing of the queued frames was taken as feedback
    # heartbeat, EMCY: kept; a boot-up counted; an EMCY latched, "no error" not
    assert link.consume(0x703, b"\x00", False, False, False, 4.0)
    assert link.consume(0x703, b"\x05", False, False, False, 4.1)
    assert link.consume(0x083, struct.pack("<HB5x", 0x4310, 9), False, False, False, 4.2)
    assert link.consume(0x083, struct.pack("<HB5x", 0, 0), False, False, False, 4.3)
    raw = link.raw(0)
    assert (raw["nmt_state"], raw["boot_ups"], raw["hb_at"]) == (5, 1, 4.1)
    assert (raw["emcy_code"], raw["emcy_register"], raw["emcy_at"], raw["emcy_count"]) == \
        (0x4310, 9, 4.2, 2)
    assert [link.emcy_rate(0, t) for t in (4.5, 5.25, 5.35)] == [2, 1, 0]  # within 1 s
    link.clear_emcy(0)
    assert link.raw(0)["emcy_at"] is None


def test_bad_mappings_are_refused_with_one_line_and_change_nothing() -> None:
    link = Cia402Link(3, 4, 0, 0, (1, GEAR, RADIUS), (1, GEAR, RADIUS))
    link.add_tpdo(0, 0x183, [(0x6041, 0, 16, False)])
    cases = [
        ((0, 0x183, [(0x6064, 0, 32, True), (0x606C, 0, 40, True)]), "exceed 64 bits"),
        ((1, 0x183, [(0x6041, 0, 16, False)]), "another wheel's TPDO"),
        ((0, 0x703, [(0x6041, 0, 16, False)]), "heartbeat or EMCY"),
        ((0, 0x184, []), "1-8 objects"),
        ((0, 0x184, [(0x6041, 0, 0, False)]), "1-64 bits"),
        ((2, 0x184, [(0x6041, 0, 16, False)]), "wheel is 0"),
    ]
    for args, why in cases:
        with pytest.raises(ValueError, match=why):
            link.add_tpdo(*args)
    assert [c for _, c, _ in link.tpdos()] == [0x183]
    with pytest.raises(ValueError, match="must map the controlword 0x6040 and the target"):
        link.set_rpdo(0, 0x203, [(0x6040, 0, 16, False)])
    with pytest.raises(ValueError, match="counts_per_rev"):
        link.set_units(0, 0.0, 1.0, 0.5)
    with pytest.raises(ValueError, match="two axes"):
        Cia402Link(3, 3, 0, 0, (1, GEAR, RADIUS), (1, GEAR, RADIUS))
    # no RPDO handed over: nothing can be encoded
    with pytest.raises(ValueError, match="not sendable"):
        link.torque_frames(0.0, 0.0)


def test_the_queue_is_bounded_and_counts_what_it_drops() -> None:
    link = Cia402Link(3, 4, 0, 0, (1, GEAR, RADIUS), (1, GEAR, RADIUS))
    for k in range(300):
        link.feed(0x583, struct.pack("<BHB4x", 0x43, k, 0), False, False, False, k * 1e-3)
    assert (link.queued, link.queue_dropped) == (256, 44)
    got = link.take_frames()
    assert len(got) == 256 and struct.unpack_from("<H", got[0][1], 1)[0] == 0  # oldest first
    assert link.queued == 0 and link.queue_dropped == 44
    # error frames are kept apart (the poll hands them on in the period)
    link.feed(0x040, b"\x00" * 8, False, False, True, 1.0)
    assert (link.queued, link.error_queued) == (0, 1)
    assert [f[:5] for f in link.take_error_frames()] == [(0x040, b"\x00" * 8, False, False, True)]
