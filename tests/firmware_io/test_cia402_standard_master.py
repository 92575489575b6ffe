"""The virtual CiA 402 drive driven by a standard master: canopen's own
``BaseNode402`` (and its SDO client, PDO maps, NMT master, EMCY consumer) on
one python-can virtual bus, not slipd's client. What a conforming master
does, the virtual drive answers as CiA 301 / CiA 402-2 say a drive does:

* one object dictionary: SDO reads of live objects (0x6041, 0x6064, 0x606C,
  0x6077, 0x6061, 0x603F, 0x1001) give the values the TPDOs carry; an SDO
  write of 0x6040 / 0x6060 / 0x6071 acts like the same write in an RPDO;
* an asynchronous RPDO (transmission type 255) acts on receipt, no SYNC
  needed; a type 254/255 TPDO is sent on change and when its event timer
  (0x18xx sub 5) runs out; a type 1 TPDO at each SYNC;
* 0x1001 carries the error register the EMCY carried, and clears (EMCY
  0x0000) on the fault reset.

Threaded (canopen's master has its own threads and timeouts): every wait is
a poll with a deadline, canopen's timeouts are raised so that a loaded
machine only makes it slower, and nothing sleeps a fixed time.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Iterator

import can
import canopen
import pytest
from canopen.profiles.p402 import BaseNode402
from polling import wait_until

from firmware_io.cia402.codec import DriveState
from firmware_io.cia402.od import SHIPPED_EDS
from hil.cia402 import VirtualCia402Node, error_register_bits

NODE = 3
RATED_MNM = 500  # the virtual drive's motor rated torque 0x6076 [mN m]


class Rig:
    def __init__(self) -> None:
        ch = f"p402-{uuid.uuid4().hex[:10]}"
        self.net = canopen.Network()
        self.net.NOTIFIER_CYCLE = 0.05  # its receive timeout: how long disconnect() waits
        self.net.connect(interface="virtual", channel=ch)
        self.node = BaseNode402(NODE, str(SHIPPED_EDS[1]))
        self.net.add_node(self.node)
        # canopen's timeouts are bounds, not waits: generous ones cost
        # nothing on an idle machine and keep a loaded one from failing.
        self.node.sdo.RESPONSE_TIMEOUT = 3.0
        for name, value in (("TIMEOUT_SWITCH_STATE_SINGLE", 3.0),
                            ("TIMEOUT_SWITCH_STATE_FINAL", 6.0),
                            ("TIMEOUT_SWITCH_OP_MODE", 3.0), ("TIMEOUT_CHECK_TPDO", 2.0),
                            # reset_from_fault always waits this out (canopen's FIXME)
                            ("TIMEOUT_RESET_FAULT", 0.05)):
            setattr(self.node, name, value)
        self.bus = can.Bus(interface="virtual", channel=ch)
        self.vnode = VirtualCia402Node(self.bus, NODE, rated_torque_mnm=RATED_MNM)
        self.vnode.set_feedback(0, 2.5, 0.0)

    def start(self) -> None:
        self.vnode.start(threaded=True)

    def vstate(self) -> DriveState:
        return self.vnode.state(0).drive_state

    def close(self) -> None:
        self.vnode.stop()
        self.net.disconnect()
        self.bus.shutdown()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


def _configure_pdos(node: BaseNode402, *, event_timer_ms: int = 20) -> None:
    """What a master typically maps: controlword, mode and target torque in
    an asynchronous RPDO; statusword and mode display in an event-driven
    TPDO with an event timer; position, velocity, torque at each SYNC."""
    node.tpdo.read()
    node.rpdo.read()
    for m in list(node.rpdo.values()) + list(node.tpdo.values()):
        m.clear()
        m.enabled = False
    r = node.rpdo[1]
    r.add_variable(0x6040)
    r.add_variable(0x6060)
    r.add_variable(0x6071)
    r.trans_type = 255
    r.enabled = True
    t = node.tpdo[1]
    t.add_variable(0x6041)
    t.add_variable(0x6061)
    t.trans_type = 255
    t.event_timer = event_timer_ms
    t.enabled = True
    t2 = node.tpdo[2]
    t2.add_variable(0x6064)
    t2.add_variable(0x606C)
    t2.trans_type = 1
    t2.enabled = True
    t3 = node.tpdo[3]
    t3.add_variable(0x6077)
    t3.trans_type = 1
    t3.enabled = True
    node.tpdo.save()
    node.rpdo.save()


def test_a_standard_master_drives_it_through_pdos(rig: Rig, caplog) -> None:
    node, vnode = rig.node, rig.vnode
    caplog.set_level(logging.WARNING, logger="canopen")
    # 1-2: the EDS the master loads is the one the drive serves
    assert node.object_dictionary[0x6041].name == "Statusword"
    rig.start()
    # 3: boot-up message, then heartbeats in pre-operational
    node.nmt.wait_for_heartbeat(3.0)
    assert node.nmt.state == "PRE-OPERATIONAL"
    # 4: the device type and supported modes over SDO (CiA 402: 0x0192 = 402)
    assert node.sdo[0x1000].raw & 0xFFFF == 402
    assert node.sdo[0x6502].raw == 0x0208  # profile torque and cyclic synchronous torque
    # 5: the producer heartbeat period the master writes is the one produced
    node.sdo[0x1017].raw = 20
    for _ in range(3):
        assert node.nmt.wait_for_heartbeat(2.0) == "PRE-OPERATIONAL"
    # 6-8: PDO configuration through canopen's maps (CiA 301 procedure:
    # COB-ID invalid, mapping count 0, entries, count, valid), read back
    _configure_pdos(node)
    assert node.sdo[0x1600][0].raw == 3
    assert [node.sdo[0x1600][i].raw for i in (1, 2, 3)] == [0x60400010, 0x60600008, 0x60710010]
    assert node.sdo[0x1800][2].raw == 255 and node.sdo[0x1800][5].raw == 20
    node.setup_402_state_machine(read_pdos=True)
    # the master found everything in PDOs: no SDO fallback warnings
    assert not [r for r in caplog.records if "not configured" in r.getMessage()], caplog.text
    # 9: operational; nothing is sent before (PDOs only in operational)
    assert node.tpdo[1].timestamp is None
    node.nmt.state = "OPERATIONAL"
    assert node.nmt.wait_for_heartbeat(2.0) == "OPERATIONAL"
    # 10: the type 255 TPDO with an event timer arrives without any SYNC,
    # and again and again while nothing changes (the event timer)
    stamps = []
    for _ in range(3):
        stamps.append(node.tpdo[1].wait_for_reception(2.0))
    assert None not in stamps and stamps[0] < stamps[1] < stamps[2]
    assert node.state == "SWITCH ON DISABLED" and vnode.syncs == 0
    # 11: the mode through the RPDO (0x6060 mapped), shown in 0x6061 of the TPDO
    node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
    assert vnode.state(0).mode == 10 and node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
    # 12: a mode the drive lacks, in the RPDO, is not applied
    node.rpdo[1]["Modes of operation"].raw = 1  # profile position: not in 0x6502
    node.rpdo[1].transmit()
    wait_until(lambda: vnode.rx_frames >= 2, 2.0, what="the RPDO received")
    assert vnode.state(0).mode == 10
    node.rpdo[1]["Modes of operation"].raw = 10
    # 13-16: the walk to operation enabled through the RPDO (shutdown,
    # switch on, enable operation), each step seen in the event-driven TPDO
    node.state = "OPERATION ENABLED"
    assert rig.vstate() is DriveState.OPERATION_ENABLED and vnode.syncs == 0
    # 17: statusword over SDO is the live one, the one the TPDO carries
    # (0x1237: operation enabled, voltage enabled, remote, following)
    assert node.sdo[0x6041].raw == node.statusword == 0x1237
    # 18: cyclic synchronous torque: 250 per mille of 0.5 N m rated, on receipt
    node.rpdo[1]["Target torque"].raw = 250
    node.rpdo[1].transmit()
    wait_until(lambda: vnode.torque_command(0) == pytest.approx(0.125), 2.0,
               what="the target torque applied")
    assert vnode.syncs == 0  # a type 255 RPDO acts without a SYNC
    # 19-21: live values over SDO: torque actual, velocity, position
    vnode.set_feedback(0, 2.5, 3.0)
    assert node.sdo[0x6077].raw == 250
    assert node.sdo[0x606C].raw == 3 * 8192  # increments/s, 8192 per revolution
    assert node.sdo[0x6064].raw == int(2.5 * 8192)
    assert node.sdo[0x6040].raw == 0x000F and node.sdo[0x6071].raw == 250
    # 22: the synchronous TPDO at a SYNC carries the same values
    node.tpdo[3].timestamp = None
    rig.net.sync.transmit()
    assert node.tpdo[3].wait_for_reception(2.0) is not None
    assert (node.tpdo[2]["Position actual value"].raw, node.tpdo[2]["Velocity actual value"].raw,
            node.tpdo[3]["Torque actual value"].raw) == (int(2.5 * 8192), 3 * 8192, 250)
    # 23-24: profile torque, the mode through the RPDO; 0x6071 over SDO acts
    # (the master's RPDO keeps its own copy, so it does not send one now)
    node.rpdo[1]["Target torque"].raw = 0
    node.op_mode = "PROFILED TORQUE"
    assert vnode.state(0).mode == 4 and rig.vstate() is DriveState.OPERATION_ENABLED
    node.sdo[0x6071].raw = -100
    assert vnode.torque_command(0) == pytest.approx(-0.05)
    assert node.sdo[0x6077].raw == -100
    # 25-29: EMCY: the drive faults on over-current; the master's EMCY
    # consumer gets code and register, and 0x1001 / 0x603F say the same
    vnode.set_feedback(0, 2.5, 0.0)
    vnode.fault(0x2310, "over-current")
    emcy = wait_until(lambda: next((e for e in node.emcy.active if e.code == 0x2310), None),
                      2.0, what="the EMCY at the master")
    assert emcy.register == error_register_bits(0x2310) == 0x03
    assert node.sdo[0x1001].raw == emcy.register
    assert node.sdo[0x603F].raw == 0x2310
    wait_until(lambda: node.is_faulted(), 2.0, what="the statusword showing the fault")
    assert node.sdo[0x6041].raw & 0x4F == 0x08 and vnode.torque_command(0) == 0.0
    # 30-33: fault reset (canopen: disable voltage, then bit 7's rising
    # edge), up to operation enabled; EMCY 0x0000 with register 0; 0x1001 clear
    node.reset_from_fault()
    assert rig.vstate() is DriveState.OPERATION_ENABLED
    reset = wait_until(lambda: next((e for e in node.emcy.log if e.code == 0x0000), None), 2.0,
                       what="the EMCY error reset")
    assert reset.register == 0 and node.emcy.active == []
    assert node.sdo[0x1001].raw == 0 and node.sdo[0x603F].raw == 0
    # 34-37: quick stop while the motor turns: the drive brakes (torque
    # against the motion) in quick stop active, and with 0x605A = 2 goes
    # to switch on disabled by itself once at rest
    assert node.sdo[0x605A].raw == 2
    vnode.set_feedback(0, 2.5, 10.0)
    node.state = "QUICK STOP ACTIVE"
    assert rig.vstate() is DriveState.QUICK_STOP_ACTIVE
    assert node.sdo[0x6041].raw & 0x6F == 0x07
    wait_until(lambda: vnode.torque_command(0) < 0.0, 2.0, what="the quick-stop ramp braking")
    vnode.set_feedback(0, 2.5, 0.0)
    wait_until(lambda: node.state == "SWITCH ON DISABLED", 2.0,
               what="switch on disabled after the ramp")
    assert vnode.torque_command(0) == 0.0
    # 38: NMT stop: the heartbeat says stopped, and a SYNC gets no TPDO
    node.nmt.state = "STOPPED"
    wait_until(lambda: node.nmt.wait_for_heartbeat(2.0) == "STOPPED", 5.0,
               what="a heartbeat saying stopped")
    before = node.tpdo[2].timestamp
    rig.net.sync.transmit()
    wait_until(lambda: vnode.syncs >= 2, 2.0, what="the SYNC received")
    node.nmt.wait_for_heartbeat(2.0)
    assert node.tpdo[2].timestamp == before


def test_a_master_without_pdos_drives_it_over_sdo(rig: Rig) -> None:
    """canopen's SDO fallback: controlword written, statusword and mode
    display read over SDO only (no PDO mapped): the same state machine."""
    node, vnode = rig.node, rig.vnode
    rig.start()
    node.nmt.wait_for_heartbeat(3.0)
    node.tpdo.read()
    node.rpdo.read()
    for m in list(node.rpdo.values()) + list(node.tpdo.values()):
        m.enabled = False
    node.tpdo.save()
    node.rpdo.save()
    node.setup_402_state_machine(read_pdos=True)
    assert 0x6040 not in node.rpdo_pointers and 0x6041 not in node.tpdo_pointers
    node.nmt.state = "OPERATIONAL"
    assert node.nmt.wait_for_heartbeat(2.0) == "OPERATIONAL"
    # 39: the mode over SDO, read back from 0x6061
    node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
    assert node.sdo[0x6061].raw == 10
    # 40: the walk over SDO (each controlword runs the state machine)
    assert node.state == "SWITCH ON DISABLED"
    node.state = "OPERATION ENABLED"
    assert rig.vstate() is DriveState.OPERATION_ENABLED
    # 41: target torque over SDO applied at once
    node.sdo[0x6071].raw = 400
    assert vnode.torque_command(0) == pytest.approx(0.2)
    # 42: disable voltage over SDO: torque off
    node.state = "SWITCH ON DISABLED"
    assert rig.vstate() is DriveState.SWITCH_ON_DISABLED and vnode.torque_command(0) == 0.0


def test_event_tpdo_inhibit_time_and_a_type_0_tpdo(rig: Rig) -> None:
    """A type 255 TPDO is sent on change no sooner than its inhibit time
    (0x1800 sub 3, 100 us); a type 0 TPDO at a SYNC only when its data changed."""
    node, vnode = rig.node, rig.vnode
    rig.start()
    node.nmt.wait_for_heartbeat(3.0)
    node.tpdo.read()
    for m in node.tpdo.values():
        m.clear()
        m.enabled = False
    t = node.tpdo[1]
    t.add_variable(0x6064)
    t.trans_type = 255
    t.inhibit_time = 3000  # 0.3 s between two frames at least
    t.enabled = True
    t0 = node.tpdo[2]
    t0.add_variable(0x6041)
    t0.trans_type = 0
    t0.enabled = True
    node.tpdo.save()
    got: list[int] = []
    t0.add_callback(lambda m: got.append(m["Statusword"].raw))
    node.nmt.state = "OPERATIONAL"
    assert t.wait_for_reception(2.0) is not None
    first = t.timestamp
    vnode.set_feedback(0, 1.0, 0.0)  # changes at once ...
    wait_until(lambda: t.timestamp != first, 5.0, what="the changed TPDO")
    assert t.timestamp - first >= 0.29  # ... but is held by the inhibit time
    assert t["Position actual value"].raw == 8192
    # type 0: at the first SYNC (new data), not at the next ones (unchanged),
    # and again at the SYNC after the statusword changed
    for _ in range(3):
        rig.net.sync.transmit()
    wait_until(lambda: vnode.syncs >= 3, 2.0, what="three SYNCs received")
    node.sdo[0x6040].raw = 0x06  # shutdown: ready to switch on (an SDO answered: the
    rig.net.sync.transmit()      # drive has handled the SYNCs before it)
    wait_until(lambda: len(got) >= 2, 2.0, what="the changed type 0 TPDO")
    assert node.sdo[0x1000].raw & 0xFFFF == 402  # a round trip: a third TPDO would be here
    assert got == [0x0240, 0x0231]  # switch on disabled; ready to switch on (voltage enabled)
