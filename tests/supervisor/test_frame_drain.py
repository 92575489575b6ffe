"""The frames the drive link does not keep reach their Python listeners from
the supervisor's drain, not from the control period: in lockstep (CiA 402,
whose SDO answers are the non-cyclic frames) the loop's step leaves an SDO
answer queued in the link, the supervisor's drain hands it to canopen's SDO
client; a queue the drain does not empty in time drops and counts."""

from __future__ import annotations

import struct

from hil.lockstep import lockstep_rig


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


def test_cia402_drives_handed_in_are_fed_from_the_network_listener() -> None:
    """Drives the caller builds receive through the caller's listener, not
    the supervisor's poller: the loop drops the core's link it would drain,
    and the axes keep reading that link, now fed from the network's listener
    (the one C++ decode, no Python decode of their frames)."""
    import can

    from firmware_io.cia402.link import NetworkFeed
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
        link = d.left._link
        assert d.right._link is link and (d.left._wheel, d.right._wheel) == (0, 1)
        feed = d.left._feed
        assert isinstance(feed, NetworkFeed) and d.right._feed is feed and feed.link is link
        for ax in (d.left, d.right):
            assert feed._on_frame in subscribed[ax.tpdo_cobs[0]]
        assert link.note_sync in d.net.sync_listeners
        # what the listener delivers is decoded by the link (this bus has no
        # nodes on it: the frame is handed in as the listener would)
        before = link.cyclic_frames
        feed._on_frame(0x700 + d.left.node_id, b"\x05", 0.0)
        assert link.cyclic_frames == before + 1
        assert d.left.node.nmt_state == 5 and d.left.node.hb_at == ls.sup._clock()
    for d in made:
        d.close()
        d.net.bus.shutdown()
