"""The core's ODrive link (slipd_core.OdriveLink) against the Python codec
and ODrive's CAN Simple definitions: the cyclic frames it keeps decode as
firmware_io.odrive.codec.decode() decodes them (and it drops what decode()
rejects, counted), feedback comes out in SI units at the wheel with the one
wheel-to-motor conversion, the torque frames are those ODriveAxis sends, and
every other frame reaches the axes' Python handlers."""

from __future__ import annotations

import math
import random
import struct

import can
import numpy as np
import pytest

from firmware_io.odrive.client import ODriveAxis
from firmware_io.odrive.codec import (
    EncoderEstimates,
    GetError,
    Heartbeat,
    SetInputTorque,
    Torques,
    decode,
)
from firmware_io.odrive.link import OdriveWheelLink, feedback_columns
from firmware_io.poller import BusPoller
from slipd_core import OdriveLink

ENC = struct.Struct("<ff")
GEAR, RADIUS = 20.0, 0.0625
COL = feedback_columns()
FEEDBACK_WIDTH = len(COL)
CYCLIC = (EncoderEstimates, Heartbeat, GetError, Torques)


def _link() -> OdriveLink:
    return OdriveLink(1, 2, (1, GEAR, RADIUS), (-1, GEAR, RADIUS))


def _read(link: OdriveLink, now: float) -> np.ndarray:
    out = np.zeros((2, FEEDBACK_WIDTH))
    link.read(now, out)
    return out


def _payloads(rng: random.Random) -> list[bytes]:
    out = [ENC.pack(1.5, -0.25), ENC.pack(3.4e38, -3.4e38), ENC.pack(math.nan, 1.0),
           ENC.pack(1.0, math.inf), struct.pack("<IBBBx", 0x800, 8, 3, 2),
           struct.pack("<IBBBx", 1, 8, 0, 1), b"\x00" * 7, b"", b"\x00" * 4]
    out += [bytes(rng.randrange(256) for _ in range(rng.choice([8, 8, 8, 6])))
            for _ in range(400)]
    return out


def test_cyclic_frames_decode_as_the_codec() -> None:
    rng = random.Random(23)
    link = _link()
    t = 0.0
    for cls in CYCLIC:
        for node in (1, 2):
            arb = node << 5 | cls.CMD_ID
            for data in _payloads(rng):
                t += 1e-3
                before = link.malformed_frames
                assert link.consume(arb, data, False, False, False, t)  # kept or dropped
                try:
                    frame = decode(arb, data)
                except Exception:  # noqa: BLE001 - what decode() rejects the link drops
                    assert link.malformed_frames == before + 1
                    continue
                assert link.malformed_frames == before
                r = _read(link, t)[node - 1]
                if cls is EncoderEstimates:
                    assert (r[COL["pos_rev"]], r[COL["vel_rev_s"]]) == (frame.pos_rev,
                                                                        frame.vel_rev_s)
                    assert r[COL["enc_at_s"]] == t and r[COL["enc_age_s"]] == 0.0
                elif cls is Heartbeat:
                    assert (int(r[COL["axis_error"]]), int(r[COL["axis_state"]]),
                            int(r[COL["procedure_result"]]), bool(r[COL["trajectory_done"]])) \
                        == (int(frame.axis_error), int(frame.axis_state),
                            int(frame.procedure_result), frame.trajectory_done)
                    assert r[COL["hb_at_s"]] == t
                elif cls is GetError:
                    assert (int(r[COL["active_errors"]]), int(r[COL["disarm_reason"]])) == \
                        (int(frame.active_errors), int(frame.disarm_reason))
                else:
                    assert (r[COL["torque_target_motor_nm"]], r[COL["torque_estimate_motor_nm"]]) \
                        == (frame.torque_target_nm, frame.torque_estimate_nm)
    assert link.malformed_frames > 20
    # not cyclic, or not these nodes: for the supervisor
    assert not link.consume(1 << 5 | 0x05, bytes(8), False, False, False, t)  # TxSdo
    assert not link.consume(3 << 5 | 0x09, ENC.pack(1, 1), False, False, False, t)
    assert not link.consume(1 << 5 | 0x09, b"", False, True, False, t)  # an RTR
    assert not link.consume(1 << 5 | 0x09, ENC.pack(1, 1), True, False, False, t)  # 29-bit


def test_feedback_in_si_at_the_wheel() -> None:
    link = _link()
    r = _read(link, 5.0)
    assert math.isnan(r[0, COL["rim_mps"]]) and r[0, COL["enc_age_s"]] == math.inf
    assert math.isnan(r[1, COL["hb_at_s"]]) and r[1, COL["hb_age_s"]] == math.inf
    link.consume(1 << 5 | 0x09, ENC.pack(10.0, 3.0), False, False, False, 1.0)
    link.consume(2 << 5 | 0x09, ENC.pack(10.0, 3.0), False, False, False, 1.25)
    link.consume(2 << 5 | 0x1C, ENC.pack(0.5, 0.25), False, False, False, 1.25)
    r = _read(link, 1.5)
    for w, direction in ((0, 1), (1, -1)):
        # the loop's conversion before the link (DriveReader): bit for bit
        scale = direction * 2.0 * math.pi / GEAR * RADIUS
        assert r[w, COL["rim_mps"]] == 3.0 * scale
        assert r[w, COL["position_m"]] == 10.0 * scale
    assert r[0, COL["enc_age_s"]] == 0.5 and r[1, COL["enc_age_s"]] == 0.25
    assert r[1, COL["torque_estimate_nm"]] == -0.25 * GEAR  # wheel side
    with pytest.raises(ValueError, match="C-contiguous"):
        link.read(0.0, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="two ODrive nodes"):
        OdriveLink(1, 1, (1, GEAR, RADIUS), (1, GEAR, RADIUS))
    with pytest.raises(ValueError, match="direction"):
        OdriveLink(1, 2, (0, GEAR, RADIUS), (1, GEAR, RADIUS))


def test_torque_frames_are_what_the_axis_sends(make_bus) -> None:
    bus, peer = make_bus(), make_bus()
    left = ODriveAxis(bus, 1, GEAR, RADIUS, direction=1, notifier=BusPoller(bus))
    right = ODriveAxis(bus, 2, GEAR, RADIUS, direction=-1, notifier=BusPoller(bus))
    link = OdriveWheelLink(left, right)
    assert link.io is None  # python-can's virtual bus: frame by frame
    for tl, tr in ((3.0, 5.0), (-0.123456789, 1e-9), (0.0, -0.0)):
        link.write(tl, tr)
        got = [peer.recv(0.5), peer.recv(0.5)]
        # what went out, as the watchdog's re-send would repeat it
        assert left.raw_snapshot().last_motor_torque_nm == float(np.float32(tl / GEAR))
        assert left.since_last_input() < 0.5 and right.since_last_input() < 0.5
        left.set_wheel_torque(tl)
        right.set_wheel_torque(tr)
        want = [peer.recv(0.5), peer.recv(0.5)]
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
            [(m.arbitration_id, bytes(m.data)) for m in want]
        assert [m.dlc for m in got] == [8, 8]
        assert decode(got[0].arbitration_id, got[0].data) == \
            SetInputTorque(1, float(np.float32(tl / GEAR)))
    # a torque no frame carries: refused, nothing sent
    with pytest.raises(ValueError, match="not sendable"):
        link.core.torque_frames(math.nan, 0.0)
    with pytest.raises(ValueError, match="not sendable"):
        link.core.torque_frames(0.0, 1e40)
    assert peer.recv(0.05) is None
    link.close()
    left.close()
    right.close()


def test_queue_is_bounded_and_counts_what_it_drops() -> None:
    link = _link()
    for k in range(300):
        link.feed(1 << 5 | 0x05, struct.pack("<BHBI", 0, k, 0, k), False, False, False, k * 1e-3)
    link.feed(1 << 5 | 0x09, ENC.pack(1.0, 2.0), False, False, False, 1.0)  # kept, not queued
    assert link.queued == 256 and link.queue_dropped == 44
    frames = link.take_frames(10)
    assert [f[0] for f in frames] == [1 << 5 | 0x05] * 10
    assert frames[3][1] == struct.pack("<BHBI", 0, 3, 0, 3) and frames[3][5] == 3e-3
    assert link.queued == 246 and len(link.take_frames()) == 246 and link.queued == 0
    assert link.cyclic_frames == 1


class _RawBus:
    """recv_raw_nowait() plays a script of raw frames (or exceptions)."""

    def __init__(self, script: list) -> None:
        self.script = list(script)

    def recv_raw_nowait(self):
        item = self.script.pop(0) if self.script else None
        if isinstance(item, Exception):
            raise item
        return item

    def recv(self, timeout: float | None = None):  # pragma: no cover - not used
        raise AssertionError("the raw path must not call recv()")


@pytest.mark.parametrize("linked", [False, True], ids=["axes", "link"])
def test_poller_routes_raw_frames_by_node(linked: bool) -> None:
    got: list[can.Message] = []
    enc1 = (1 << 5 | 0x09, ENC.pack(2.0, 0.5), False, False, False)
    enc2 = (2 << 5 | 0x09, ENC.pack(7.0, 1.5), False, False, False)
    sdo1 = (1 << 5 | 0x05, struct.pack("<BHBI", 0, 7, 0, 42), False, False, False)
    other = (9 << 5 | 0x09, ENC.pack(9.0, 9.0), False, False, False)
    error = (0x20000080, b"\x00" * 8, True, False, True)
    bus = _RawBus([enc1, enc2, sdo1, other, can.CanOperationError("could not unpack received "
                                                                   "message"), error, None])
    poller = BusPoller(bus, on_error=lambda exc: None)  # type: ignore[arg-type]
    a1 = ODriveAxis(bus, 1, notifier=poller)  # type: ignore[arg-type]
    a2 = ODriveAxis(bus, 2, notifier=poller)  # type: ignore[arg-type]
    link = None
    if linked:
        link = OdriveLink(1, 2, (1, 1.0, RADIUS), (1, 1.0, RADIUS))
        a1.attach_link(link, 0)
        a2.attach_link(link, 1)
        poller.attach_link(link, lambda: 4.0)
    poller.add_listener(got.append)  # an unrouted listener
    assert poller.poll() == 5
    if linked:
        # the poll touched the cyclic frames and the error frame only (the
        # bus's health is the period's judgement): the rest wait in the
        # link's queue for the supervisor's drain
        assert [m.arbitration_id for m in got] == [error[0]] and a1.sdo_answer(7) is None
        assert link is not None and link.queued == 2 and link.error_queued == 0
        assert poller.dispatch_queued() == 2 and link.queued == 0 and poller.dispatched == 2
    assert a1.latest_feedback()[2] == EncoderEstimates(1, 2.0, 0.5)
    assert a2.latest_feedback()[2] == EncoderEstimates(2, 7.0, 1.5)
    assert a1.sdo_answer(7) is not None and a1.sdo_answer(7)[0] == 42
    assert a1.raw_snapshot().error_frames == 1 and a2.raw_snapshot().error_frames == 1
    ids = [m.arbitration_id for m in got]
    if linked:  # the link's cyclic frames reach no Python listener
        assert link is not None and link.cyclic_frames == 2
        assert ids == [error[0], sdo1[0], other[0]]
        assert a1.latest("encoder")[1] == 4.0
        assert a1.raw_snapshot().frames_received == 1  # the SDO answer only
    else:
        assert ids == [enc1[0], enc2[0], sdo1[0], other[0], error[0]]
        assert a1.raw_snapshot().frames_received == 2
    assert poller.errors == 1
    a1.close()
    a2.close()
    assert poller.listeners == [got.append]


def test_an_axis_feeds_its_link_from_a_notifier(make_bus) -> None:
    bus, peer = make_bus(), make_bus()
    left = ODriveAxis(bus, 1, GEAR, RADIUS)
    right = ODriveAxis(bus, 2, GEAR, RADIUS, direction=-1)  # the same Notifier
    link = OdriveWheelLink(left, right)
    t0 = left._clock()
    peer.send(can.Message(arbitration_id=2 << 5 | 0x01, is_extended_id=False,
                          data=struct.pack("<IBBBx", 0, 8, 0, 0)))
    assert right.wait_for("heartbeat", 2.0, newer_than=t0)
    assert int(right.latest("heartbeat")[0].axis_state) == 8
    assert link.core.cyclic_frames == 1 and right.raw_snapshot().frames_received == 0
    link.close()
    left.close()
    right.close()
