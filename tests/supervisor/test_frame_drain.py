"""The frames the drive link does not keep reach their Python listeners from
the supervisor's drain, not from the control period: in lockstep (CiA 402,
whose SDO answers are the non-cyclic frames) the loop's step leaves an SDO
answer queued in the link, the supervisor's drain hands it to canopen's SDO
client; a queue the drain does not empty in time drops and counts."""

from __future__ import annotations

import struct

from slipd.lockstep import lockstep_rig


def test_sdo_answers_wait_for_the_supervisors_drain_not_the_period() -> None:
    with lockstep_rig("floor-a", seed=3, protocol="cia402") as ls:
        ls.run_for(0.2)  # configured over SDO: the answers came through the drain
        sup = ls.sup
        drives = sup._cia402
        assert drives is not None and drives.left.node.configured
        link = sup.loop.link.core
        node = drives.left.node_id
        client = drives.left.node.node.sdo
        # an expedited upload request of 0x1000 device type, answered by the node
        drives.net.send(0x600 + node, struct.pack("<BHB4x", 0x40, 0x1000, 0))
        before = sup.status()["can"]["dispatched"]
        ls.robot.step()
        sup.loop.step_lockstep(True, 0.0)  # one period without the drain
        ls.robot.step()
        sup.loop.step_lockstep(True, 0.0)
        assert link.queued >= 1 and client.responses.empty()
        assert sup.dispatch_frames() >= 1 and link.queued == 0
        answer = client.responses.get_nowait()
        assert answer[0] & 0xE0 == 0x40 and struct.unpack_from("<H", answer, 1)[0] == 0x1000
        assert struct.unpack_from("<I", answer, 4)[0] & 0xFFFF == 402  # a CiA 402 device
        can_status = sup.status()["can"]
        assert can_status["dispatched"] > before and can_status["queue_dropped"] == 0
        # the rig's own steps drain every period: the robot keeps going
        ls.run_for(0.1)
        assert link.queued == 0 and sup.fault is None


def test_cia402_drives_handed_in_keep_their_own_decoding() -> None:
    """Drives the caller builds receive through the caller's listener, not
    the supervisor's poller: nothing would feed the core's link, so the loop
    has none and the axes keep decoding their TPDOs themselves."""
    import can

    from slipd.cia402_drives import Cia402Drives

    made: list[Cia402Drives] = []

    def build(cfg, clock):
        bus = can.Bus(interface="virtual", channel=f"{cfg.can.channel}-own")
        d = Cia402Drives(cfg, bus, clock=clock)
        made.append(d)
        return d.left, d.right

    with lockstep_rig("floor-a", seed=3, protocol="cia402", drivers=build) as ls:
        assert ls.sup.loop.link is None
        d = made[0]
        subscribed = d.net.network.subscribers
        for ax in (d.left, d.right):
            assert ax._link is None and ax.tpdo_cobs[0] in subscribed
            assert ax._on_sync_sent in d.net.sync_listeners
    for d in made:
        d.close()
        d.net.bus.shutdown()
