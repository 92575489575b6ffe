"""A single stall longer than loop.stall_fault_s faults while driving (issue
12, item 3); in lockstep, the stall is injected with ``step(late=S)``."""

import pytest

from firmware_io.odrive.codec import AxisState
from slipd.safety import FaultCode, State


def _running(make_rig):
    rig = make_rig()
    rig.wait_until(rig.ready, 5.0, what="ready")
    rig.sup.start({"type": "line", "length_m": 2.0})
    rig.wait_state(State.RUNNING, 5.0)
    rig.run_for(0.5)
    return rig


def test_one_long_stall_faults_and_takes_the_torque_off(make_rig):
    rig = _running(make_rig)
    assert rig.sup.cfg.loop.stall_fault_s == pytest.approx(0.05)
    rig.ls.step(1, late=0.0706)  # with the period: the 71.6 ms stall of the issue
    assert rig.sup.state is State.FAULT
    assert rig.sup.fault.code is FaultCode.LOOP_STALL and "71.6 ms" in rig.sup.fault.reason
    rig.wait_until(lambda: all(d.state().axis_state == AxisState.IDLE
                               for d in rig.robot.drives), 2.0, what="virtual drives idle")
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)


def test_a_stall_within_the_bound_and_idle_stalls_do_not_fault(make_rig):
    rig = _running(make_rig)
    rig.ls.step(1, late=0.03)
    assert rig.sup.state is State.RUNNING and rig.sup.fault is None
    rig.sup.stop()
    rig.wait_state(State.IDLE, 10.0)
    rig.ls.step(1, late=0.5)  # nothing is driven: nothing to stop
    rig.run_for(0.05)
    assert rig.sup.fault is None
