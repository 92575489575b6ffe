"""`slipd drives` on CiA 402 nodes: device type, supported modes, the PDO
mapping and the heartbeat time read over SDO, in lockstep (the virtual
nodes answer when their frames are delivered)."""

from __future__ import annotations

import uuid

from firmware_io.bus import open_bus
from firmware_io.clock import SimClock
from firmware_io.poller import BusPoller
from hil.lockstep import lockstep_config, protocol_sections
from hil.robot import VirtualRobot
from slipd.cia402_survey import render_cia402, survey_cia402


def _survey(robot_kwargs: dict | None = None, drives: dict | None = None) -> str:
    ch = f"cs-{uuid.uuid4().hex[:10]}"
    clock = SimClock()
    robot = VirtualRobot("floor-a", can_interface="virtual", can_channel=ch, clock=clock,
                         lockstep=True, drives="cia402", **(robot_kwargs or {}))
    robot.start()
    bus = open_bus("virtual", ch)
    try:
        sections = protocol_sections(robot, {"drives": drives or {}})
        cfg = lockstep_config(ch, robot.imu_path, "/tmp", sections)
        poller = BusPoller(bus, use_batch=False)

        def deliver() -> None:
            robot.deliver_frames()
            poller.poll()

        reports = survey_cia402(bus, cfg, clock=clock, deliver=deliver,
                                listener_sink=poller.add_listener)
        return render_cia402(reports), [r.ok for r in reports]
    finally:
        bus.shutdown()
        robot.stop()


def test_drives_lists_and_checks_cia402_nodes():
    text, ok = _survey()
    print(text)
    assert ok == [True, True]
    assert "CiA 402 node 1 (axes 0): ok" in text and "CiA 402 node 2 (axes 0): ok" in text
    assert "device type 0x00020192 (profile 402)" in text
    assert "supported drive modes 0x00000208 (profile_torque, cyclic_sync_torque)" in text
    assert "slipd would use cyclic_sync_torque (10)" in text
    assert "producer heartbeat 0x1017 100 ms" in text
    assert "DC link circuit voltage 0x6079 24000 mV" in text
    assert "RPDO 1 mapping" in text and "TPDO 2 mapping" in text
    # the virtual nodes' velocity is in increments/s: no 0x60A9 in the drive
    assert "axis 0: SI unit velocity 0x60A9: SDO abort 0x06020000" in text


def test_drives_checks_the_velocity_unit_against_the_drives_0x60a9():
    text, ok = _survey({"cia402_velocity_unit": "0.001rpm"})
    print(text)
    assert ok == [False, False]
    assert ("axis 0: SI unit velocity 0x60A9 0xFDB44700 (0.001 rpm) (velocity_unit = "
            "increments_per_s)") in text
    assert "! axis 0: velocity 0x606C is in 0.001rpm (0x60A9), velocity_unit says " \
           "increments_per_s" in text
    text, ok = _survey({"cia402_velocity_unit": "0.001rpm"}, {"velocity_unit": "from_drive"})
    assert ok == [True, True], text


def test_drives_names_what_is_wrong():
    text, ok = _survey({"cia402_modes": 0x0001}, {"right_node_id": 9})
    print(text)
    assert ok == [False, False]
    assert "axis 0: offers no torque mode (needs 10 or 4)" in text
    assert "CiA 402 node 9 (axes 0): PROBLEM" in text
    assert "does not answer SDO" in text
