"""A failing CAN bus (issue 11, item 4), in lockstep: error frames and
failed sends injected on purpose (VirtualRobot.send_error_frame, FaultyBus).

Bus-off faults in the cycle that reads it (CAN_BUS_OFF, category 0); the
drives' watchdogs idle the wheels since nothing reaches them; counters and
the bus state are in status; when the bus is back (the kernel's restart
report, or heartbeats again) reset arms as before."""

from __future__ import annotations

import errno

import pytest

from firmware_io.can_errors import (
    CAN_ERR_BUSOFF,
    CAN_ERR_CNT,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_RESTARTED,
)
from firmware_io.odrive.codec import AxisState
from hil.faulty_bus import FaultyBus
from hil.lockstep import lockstep_rig
from slipd.safety import FaultCode, State


def _cruise(ls) -> None:  # type: ignore[no-untyped-def]
    ls.wait_ready()
    ls.sup.start({"type": "line", "length_m": 4.0, "v_max_mps": 0.5})
    ls.wait_state(State.RUNNING, 5.0)
    ls.run_for(1.0)


def test_bus_off_faults_in_the_cycle_that_reads_it_and_recovers() -> None:
    with lockstep_rig("floor-a", daemon_bus=FaultyBus) as ls:
        _cruise(ls)
        ls.robot.send_error_frame(CAN_ERR_BUSOFF)
        ls.daemon_bus.fail_sends(errno.ENETDOWN)  # the controller sends nothing now
        ls.step(1)
        sup = ls.sup
        assert sup.state is State.FAULT and sup.fault.code is FaultCode.CAN_BUS_OFF
        assert "CAN bus off (bus-off)" in sup.fault.reason
        bus = sup.status()["can"]["bus"]
        assert bus["state"] == "bus-off" and bus["bus_off_count"] == 1
        assert bus["error_frames"] == 1
        # Nothing reaches the drives: their own watchdogs (0.1 s) idle them.
        ls.run_for(0.15)
        assert all(d.state().axis_state == AxisState.IDLE for d in ls.robot.drives)
        assert all(d.torque_command() == 0.0 for d in ls.robot.drives)
        with pytest.raises(Exception, match="the robot has been moving"):
            sup.reset()  # the robot coasts on (category 0)
        ls.run_until(lambda: sup.loop.moving_s() is None, 20.0, what="at rest")
        with pytest.raises(Exception, match="bus|drive|send"):
            sup.reset()  # the bus is still off: reset cannot reach the drives
        # The kernel restarts the controller (restart-ms) and says so.
        ls.daemon_bus.heal()
        ls.robot.send_error_frame(CAN_ERR_RESTARTED)
        ls.run_for(0.1)
        bus = sup.status()["can"]["bus"]
        assert bus["state"] == "error-active" and bus["restarts"] == 1
        assert sup.reset()["state"] == "idle"
        ls.run_for(0.3)  # Clear_Errors reached the drives (the latched watchdog error)
        sup.start({"type": "line", "length_m": 0.5, "v_max_mps": 0.3})
        ls.wait_state(State.RUNNING, 5.0)
        assert ls.wait_state({State.IDLE, State.FAULT}, 10.0) is State.IDLE, sup.fault


def test_interface_down_on_send_faults_at_once() -> None:
    """No error frame (a filter, an adapter that reports none): the first
    send that fails with ENETDOWN faults."""
    with lockstep_rig("floor-a", daemon_bus=FaultyBus) as ls:
        _cruise(ls)
        ls.daemon_bus.fail_sends(errno.ENETDOWN)
        ls.step(1)
        assert ls.sup.state is State.FAULT and ls.sup.fault.code is FaultCode.CAN_BUS_OFF
        assert "Network is down" in ls.sup.fault.reason
        assert ls.sup.status()["can"]["send_errors"] >= 1


def test_a_full_transmit_queue_faults_after_the_streak() -> None:
    with lockstep_rig("floor-a", daemon_bus=FaultyBus) as ls:
        _cruise(ls)
        limit = ls.sup.cfg.drives.send_error_streak_limit
        assert limit == 5
        ls.daemon_bus.fail_sends(errno.ENOBUFS)
        ls.step(limit - 1)
        assert ls.sup.state is State.RUNNING  # a few lost frames: counted, not yet a fault
        ls.step(1)
        assert ls.sup.state is State.FAULT and ls.sup.fault.code is FaultCode.DRIVE_SEND_FAILED
        assert f"{limit} consecutive sends failed" in ls.sup.fault.reason


def test_error_passive_and_idle_bus_off_are_reported_not_faulted() -> None:
    with lockstep_rig("floor-a", daemon_bus=FaultyBus) as ls:
        _cruise(ls)
        data = bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 130, 5])
        ls.robot.send_error_frame(CAN_ERR_CRTL | CAN_ERR_CNT, data)
        ls.step(1)
        assert ls.sup.state is State.RUNNING
        bus = ls.sup.status()["can"]["bus"]
        assert bus["state"] == "error-passive" and bus["error_frames"] == 1
        assert "tx errors 130, rx errors 5" in bus["last_error"]
        ls.sup.stop()
        ls.wait_state(State.IDLE, 10.0)
        ls.robot.send_error_frame(CAN_ERR_BUSOFF)
        ls.step(1)
        assert ls.sup.state is State.IDLE and ls.sup.fault is None
        ls.run_for(0.2)  # the heartbeats still arrive: the bus is back
        assert ls.sup.status()["can"]["bus"]["state"] == "error-active"
        assert any("CAN bus off" in w["message"] for w in ls.sup.status()["warnings"])
        assert ls.sup.status()["can"]["bus"]["bus_off_count"] == 1
