"""Get_Error (0x03) on request: the client sends the RTR, the virtual ODrive
answers with its active errors and the reason it last disarmed, and the
answer is what ODrive's 0.6.10 DBC says (``Active_Errors`` bits 0-31,
``Disarm_Reason`` bits 32-63), decoded strictly with cantools from the
frame on the bus, not from slipd's own codec."""

from __future__ import annotations

import cantools

from firmware_io.dbc import ODRIVE_DBC_PATH
from firmware_io.odrive.codec import AxisState, ODriveError

ODRIVE = cantools.database.load_file(str(ODRIVE_DBC_PATH))
GET_ERROR = 0x03


def _answers(sniffer, node: int) -> list[dict]:
    """Every Get_Error of ``node`` the sniffer saw, decoded by ODrive's DBC;
    the RTRs that asked for them, as None."""
    out: list[dict] = []
    while (msg := sniffer.recv(0)) is not None:
        if msg.arbitration_id != (node << 5 | GET_ERROR):
            continue
        if msg.is_remote_frame:
            out.append(None)
            continue
        m = ODRIVE.get_message_by_frame_id(msg.arbitration_id)
        assert m.name == f"Axis{node}_Get_Error" and m.length == len(msg.data) == 8
        out.append(m.decode(msg.data, decode_choices=False, allow_truncated=False,
                            allow_excess=False))
    return out


def test_get_error_answers_with_the_disarm_reason(make_sim_rig, make_bus):
    rig = make_sim_rig(node_id=1)
    sniffer = make_bus()
    rig.drive.configure_watchdog(True, 0.05)
    rig.axis.arm()
    rig.step_until(lambda: rig.drive.state().axis_state is AxisState.CLOSED_LOOP_CONTROL, 0.01)
    rig.step(100)  # unfed: the watchdog expires and disarms the axis
    assert rig.drive.state().axis_state is AxisState.IDLE
    _answers(sniffer, 1)
    sent_at = rig.clock()
    rig.axis.request_errors()
    rig.step(2)
    seen = _answers(sniffer, 1)
    assert seen[0] is None and len(seen) == 2  # the RTR, then its answer
    wd = int(ODriveError.WATCHDOG_TIMER_EXPIRED)
    assert seen[1] == {"Active_Errors": wd, "Disarm_Reason": wd}
    snap = rig.axis.raw_snapshot()
    assert snap.received_at["error"] > sent_at
    assert snap.error.disarm_reason == ODriveError.WATCHDOG_TIMER_EXPIRED
    # Clear_Errors clears both words
    rig.axis.clear_errors()
    rig.step(1)
    rig.axis.request_errors()
    rig.step(2)
    assert _answers(sniffer, 1)[-1] == {"Active_Errors": 0, "Disarm_Reason": 0}


def test_transient_error_leaves_only_the_disarm_reason(make_sim_rig, make_bus):
    """A condition over by the next message (a bus voltage dip): the
    heartbeat shows IDLE without errors; Get_Error still says why."""
    rig = make_sim_rig(node_id=2)
    sniffer = make_bus()
    rig.axis.arm()
    rig.step_until(lambda: rig.drive.state().axis_state is AxisState.CLOSED_LOOP_CONTROL, 0.01)
    rig.drive.force_transient_error(ODriveError.DC_BUS_UNDER_VOLTAGE)
    rig.step(30)
    hb = rig.axis.raw_snapshot().heartbeat
    assert hb.axis_state is AxisState.IDLE and hb.axis_error == ODriveError.NONE
    _answers(sniffer, 2)
    rig.axis.request_errors()
    rig.step(2)
    uv = int(ODriveError.DC_BUS_UNDER_VOLTAGE)
    assert _answers(sniffer, 2)[-1] == {"Active_Errors": 0, "Disarm_Reason": uv}
