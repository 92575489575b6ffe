"""Every frame slipd's drive client and the virtual ODrive put on the bus
decodes strictly with ODrive's DBC for firmware 0.6.10 (and with
slipd_odrive.dbc).

A third python-can ``virtual`` bus on the lockstep rig's channel records
every frame while the daemon arms, drives a line, stops, e-stops and resets;
then each of the client's commands is sent once more by hand (Set_Input_Vel,
Set_Limits, the RTRs) and the virtual drives answer the RTRs. cantools
decodes each data frame at its strictest (exact length, no excess); an RTR
frame must be for a message the DBC has, with the DBC's length as its DLC.
"""

from __future__ import annotations

import collections

import can
import cantools

from firmware_io.dbc import DBC_PATH, ODRIVE_DBC_PATH
from firmware_io.odrive import codec
from hil.lockstep import lockstep_rig
from slipd.safety import State

ODRIVE = cantools.database.load_file(str(ODRIVE_DBC_PATH))
SLIPD = cantools.database.load_file(str(DBC_PATH))


def _drain(bus: can.BusABC, out: list[can.Message]) -> None:
    while (msg := bus.recv(0.0)) is not None:
        out.append(msg)


REQUESTED = ("encoder", "error", "bus", "torques", "version", "iq", "temperature", "powers",
             "address")


def test_every_emitted_frame_decodes_strictly_with_odrives_dbc():
    frames: list[can.Message] = []
    with lockstep_rig("floor-a") as ls:
        tap = can.Bus(interface="virtual", channel=ls.sup.cfg.can.channel,
                      receive_own_messages=False)
        try:
            ls.wait_ready()
            ls.sup.start({"type": "line", "length_m": 1.0})
            ls.run_until(lambda: ls.sup.state is State.RUNNING, 5.0, "running")
            ls.run_for(0.5)
            ls.sup.stop()
            ls.run_until(lambda: ls.sup.state is State.IDLE, 10.0, "idle")
            ls.sup.estop()
            ls.run_for(0.2)
            ls.sup.reset()
            ls.run_for(0.2)
            for axis in ls.sup.drivers:  # the client's other commands and requests
                axis.set_input_vel(0.0, 0.0)
                axis.set_limits(10.0, 5.0)
                axis.set_controller_mode(codec.ControlMode.TORQUE)
                axis.clear_errors(identify=False)
                axis.set_input_pos(0.0, 0.0, 0.0)
                axis.set_traj_vel_limit(2.0)
                axis.set_traj_accel_limits(1.0, 1.0)
                axis.set_traj_inertia(0.0)
                axis.set_pos_gain(20.0)
                axis.set_vel_gains(0.16, 0.0)
                for kind in REQUESTED:
                    axis.request(kind)
                axis.disarm()
            ls.run_for(0.2)  # the drives answer the requests
            _drain(tap, frames)
        finally:
            tap.shutdown()

    by_name: collections.Counter[str] = collections.Counter()
    remote_by_name: collections.Counter[str] = collections.Counter()
    remote = 0
    for msg in frames:
        assert not msg.is_extended_id and not msg.is_error_frame
        spec = ODRIVE.get_message_by_frame_id(msg.arbitration_id)
        ours = SLIPD.get_message_by_frame_id(msg.arbitration_id)
        if msg.is_remote_frame:
            assert msg.dlc == spec.length and len(msg.data) == 0, spec.name
            remote += 1
            remote_by_name[spec.name.split("_", 1)[1]] += 1
            continue
        data = bytes(msg.data)
        assert len(data) == spec.length, (spec.name, data.hex())
        for db_msg in (spec, ours):
            if db_msg.signals:
                db_msg.decode(data, decode_choices=True, allow_truncated=False,
                              allow_excess=False)
        codec.decode(msg.arbitration_id, data)  # and slipd's own decoder
        by_name[spec.name.split("_", 1)[1]] += 1

    print(f"{len(frames)} of {len(frames)} frames decode strictly with ODrive's 0.6.10 DBC "
          f"({remote} RTR): {dict(sorted(by_name.items()))}")
    # what the run must have exercised, from both sides
    for name in ("Heartbeat", "Get_Encoder_Estimates", "Set_Axis_State", "Set_Input_Torque",
                 "Set_Controller_Mode", "Clear_Errors", "Estop", "Set_Input_Vel",
                 "Set_Limits", "Get_Error", "Get_Bus_Voltage_Current", "Get_Torques",
                 "Get_Version", "Get_Iq", "Get_Temperature", "Get_Powers", "Address",
                 "RxSdo", "TxSdo", "Set_Input_Pos", "Set_Traj_Vel_Limit",
                 "Set_Traj_Accel_Limits", "Set_Traj_Inertia", "Set_Pos_Gain", "Set_Vel_Gains"):
        assert by_name[name] > 0, name
    assert by_name["Set_Input_Torque"] > 1000
    # the 9 requests from each axis; Get_Version also from the arm check, bus,
    # temperature and Iq also from the health polling (slipd.health)
    for name in ("Get_Encoder_Estimates", "Get_Error", "Get_Torques", "Get_Powers", "Address"):
        assert remote_by_name[name] == 2, name
    for name in ("Get_Version", "Get_Bus_Voltage_Current", "Get_Temperature", "Get_Iq"):
        assert remote_by_name[name] > 2, name
    assert remote == sum(remote_by_name.values())
