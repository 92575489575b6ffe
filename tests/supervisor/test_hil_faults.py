"""Faults against the virtual robot (in process): each asserts the resulting
state, the fault code, zero torque and idle drives where it must, and that
the daemon keeps running (status answers, reset works)."""

from __future__ import annotations

import math
import struct

import can
import numpy as np
import pytest

from firmware_io.odrive.client import ODriveAxis
from firmware_io.odrive.codec import AxisState, ODriveError
from firmware_io.odrive.link import feedback_columns
from slipd.safety import FaultCode, State
from slipd.supervisor import CommandError

LONG_LINE = {"type": "line", "length_m": 20.0, "v_max_mps": 0.5}


def _running(rig, wait_until, spec=LONG_LINE):
    wait_until(lambda: rig.ready(), 5.0, what="drives and IMU heard from")
    rig.sup.start(spec)
    assert rig.wait_state({State.RUNNING, State.FAULT}, 5.0) is State.RUNNING, rig.sup.fault
    rig.run_for(0.3)


def _assert_safe(rig, wait_until, code):
    """FAULT latched with `code`, torque zero, both drives idle."""
    assert rig.wait_state(State.FAULT, 5.0) is State.FAULT
    f = rig.sup.fault
    assert f is not None and f.code is code, f
    assert f.reason and "\n" not in f.reason
    # (a CiA 402 drive brakes on its own fault reaction ramp, 0x605E, then
    # holds zero torque)
    wait_until(lambda: all(d.state().axis_state == AxisState.IDLE and d.torque_command() == 0.0
                           for d in rig.robot.drives), 2.0, what="virtual drives idle, torque 0")
    st = rig.sup.status()
    assert st["state"] == "fault" and st["fault"]["code"] == int(code)
    assert st["torque"]["tau_nm"] == [0.0, 0.0] or st["loop"]["alive"]
    return f


def _reset_once_at_rest(rig):
    """A category 0 fault leaves the robot coasting: reset is refused while
    it moves, and goes through once it stands."""
    if rig.sup.loop.moving_s() is not None:
        with pytest.raises(CommandError, match="cannot reset: the robot has been moving"):
            rig.sup.reset()
    rig.wait_until(lambda: rig.sup.loop.moving_s() is None, 20.0, what="at rest")
    return rig.sup.reset()


# A silent drive: no encoder estimate (ODrive), no TPDO answer to the SYNCs (CiA 402).
SILENT_CODE = {"odrive": FaultCode.DRIVE_ENCODER_STALE,
               "cia402": FaultCode.DRIVE_SYNC_RESPONSE_MISSED}


def test_driver_silent(make_rig, wait_until, protocol):
    rig = make_rig(protocol=protocol)
    _running(rig, wait_until)
    rig.robot.silence_drive(1)
    f = _assert_safe(rig, wait_until, SILENT_CODE[protocol])
    assert "right" in f.reason
    # still silent: reset is possible (the robot judged by the wheel still
    # heard) but a start is refused with a reason
    _reset_once_at_rest(rig)
    assert rig.sup.state is State.IDLE
    with pytest.raises(CommandError, match="right drive"):
        rig.sup.start(LONG_LINE)
    rig.robot.silence_drive(1, False)
    wait_until(lambda: rig.ready(), 3.0, what="drive back")
    rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None


def test_drive_error(make_rig, wait_until, protocol):
    rig = make_rig(protocol=protocol)
    _running(rig, wait_until)
    if protocol == "cia402":
        # EMCY 0x2310 (CiA 301 class 0x2xxx current): the drive faults
        rig.robot.force_drive_error(0, 0x2310)
        f = _assert_safe(rig, wait_until, FaultCode.DRIVE_ERROR)
        assert "EMCY 0x2310 (current: continuous over-current)" in f.reason, f.reason
        assert "left" in f.reason
        assert _reset_once_at_rest(rig)["state"] == "idle"
        wait_until(lambda: rig.robot.drives[0].state().drive_state.value == "switch on disabled",
                   2.0, what="fault reset (controlword bit 7 rising) reached the drive")
        rig.sup.start({"type": "line", "length_m": 0.3})
        assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None
        return
    rig.robot.force_drive_error(0, "DRV_FAULT")
    f = _assert_safe(rig, wait_until, FaultCode.DRIVE_ERROR)
    assert "DRV_FAULT" in f.reason and "left" in f.reason
    assert _reset_once_at_rest(rig)["state"] == "idle"
    wait_until(lambda: rig.robot.drives[0].state().active_errors == ODriveError.NONE, 2.0,
               what="Clear_Errors reached the drive")


def test_drive_refuses_closed_loop(make_rig, wait_until, protocol):
    rig = make_rig(sections={"drives": {"arm_timeout_s": 0.5}}, protocol=protocol)
    if protocol == "cia402":  # stays switched on: enable operation refused
        rig.robot.drives[1].node.axes[rig.robot.drives[1].axis].refuse_enable = True
    else:
        rig.robot.drives[1]._calibrated = False  # firmware answers NOT_CALIBRATED, stays IDLE
    wait_until(lambda: rig.ready(), 5.0)
    rig.sup.start(LONG_LINE)
    f = _assert_safe(rig, wait_until, FaultCode.DRIVE_REFUSED_CLOSED_LOOP)
    assert "right" in f.reason and "closed loop" in f.reason


def test_watchdog_fed_while_running(make_rig, wait_until):
    """The drives' watchdogs are on (0.1 s) and the loop feeds them: a run
    longer than the timeout ends without WATCHDOG_TIMER_EXPIRED."""
    rig = make_rig()
    assert all(d.state().watchdog_enabled for d in rig.robot.drives)
    _running(rig, wait_until)
    rig.run_for(0.5)
    assert rig.sup.state is State.RUNNING
    assert all(d.state().axis_state == AxisState.CLOSED_LOOP_CONTROL for d in rig.robot.drives)
    rig.sup.stop()
    assert rig.wait_state(State.IDLE, 5.0) is State.IDLE


def test_imu_unplug_fault_then_replug(make_rig, wait_until):
    rig = make_rig()
    _running(rig, wait_until)
    rig.robot.unplug_imu()
    _assert_safe(rig, wait_until, FaultCode.IMU_STALE)
    rig.robot.replug_imu()
    wait_until(lambda: rig.ready(), 5.0, what="IMU reconnected")
    st = rig.sup.status()["imu"]
    assert st["connected"] and st["disconnects"] >= 1 and st["reconnects"] >= 1
    rig.sup.reset()
    rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None


def test_imu_unplug_degrades(make_rig, wait_until):
    rig = make_rig(sections={"imu": {"on_stale": "degrade"}})
    _running(rig, wait_until)
    rig.robot.unplug_imu()
    wait_until(lambda: rig.sup.status()["estimation"]["heading_source"] == "odometry", 3.0,
               what="heading from odometry")
    rig.run_for(0.3)
    assert rig.sup.state is State.RUNNING
    st = rig.sup.status()
    assert st["imu"]["degraded"]
    wait_until(lambda: any(w["code"] == 130 for w in rig.sup.status()["warnings"]), 2.0,
               what="IMU_DEGRADED warning")
    rig.robot.replug_imu()
    wait_until(lambda: rig.sup.status()["estimation"]["heading_source"] == "imu", 5.0,
               what="heading from the IMU again")
    assert rig.sup.state is State.RUNNING
    rig.sup.stop()
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE


def test_bad_frames_and_garbage_bytes(make_rig, wait_until):
    rig = make_rig()
    _running(rig, wait_until)
    # (the "bad_enum" kind, a heartbeat with axis state 99, is well-formed and
    # delivered: test_unknown_axis_state_faults_naming_it)
    for kind in ("short", "truncated", "nan", "unknown_cmd"):
        for i in (0, 1):
            rig.robot.inject_bad_frame(i, kind)
    for _ in range(5):
        rig.robot.inject_imu_garbage(64)
        rig.run_for(0.02)
    rig.run_for(0.3)
    assert rig.sup.state is State.RUNNING, rig.sup.fault
    st = rig.sup.status()
    assert sum(d["malformed_frames"] for d in st["drives"]) >= 6
    assert st["imu"]["dropped_bytes"] > 0 or st["imu"]["bad_checksums"] > 0
    rig.sup.stop()
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE


def test_unknown_axis_state_faults_naming_it(make_rig, wait_until):
    """A heartbeat with an axis state no firmware defines (99) is delivered,
    not dropped as malformed: while running it is a fault naming the raw state."""
    rig = make_rig()
    _running(rig, wait_until)
    malformed = rig.sup.drivers[1].raw_snapshot().malformed_frames
    rig.robot.inject_bad_frame(1, "bad_enum")
    f = _assert_safe(rig, wait_until, FaultCode.DRIVE_LEFT_CLOSED_LOOP)
    assert "right drive (node 1)" in f.reason and "axis state 99 (unknown)" in f.reason
    assert rig.sup.drivers[1].raw_snapshot().malformed_frames == malformed


@pytest.mark.parametrize("state", [5, 99])
def test_unknown_axis_state_delivers_the_error_word(make_rig, wait_until, state):
    """The drive reports DRV_FAULT in a heartbeat whose state slipd's table
    did not know (5, SENSORLESS_CONTROL, before 0.6.10's table; 99): the
    error word reaches the daemon and names the fault."""
    rig = make_rig()
    _running(rig, wait_until)
    drive = rig.robot.drives[1]
    data = struct.pack("<IBBBx", int(ODriveError.DRV_FAULT), state, 0, 0)
    drive.bus.send(can.Message(arbitration_id=1 << 5 | 0x01, data=data, is_extended_id=False))
    f = _assert_safe(rig, wait_until, FaultCode.DRIVE_ERROR)
    assert "right drive (node 1)" in f.reason and "DRV_FAULT" in f.reason


def test_nan_in_feedback(make_rig, wait_until):
    """A NaN wheel speed reaching the loop (the drive link refuses NaN
    frames, so the link's feedback row is patched to carry one)."""
    rig = make_rig()
    _running(rig, wait_until)
    assert isinstance(rig.sup.drivers[0], ODriveAxis)
    fb = rig.sup.loop._feedback
    assert fb is not None
    real = fb._read

    def nan_read(now, out):
        real(now, out)
        out[0, feedback_columns()["rim_mps"]] = math.nan

    fb._read = nan_read
    f = _assert_safe(rig, wait_until, FaultCode.NONFINITE_MEASUREMENT)
    assert "left" in f.reason and "nan" in f.reason


def test_invalid_gains_at_run_time(make_rig, wait_until):
    rig = make_rig()
    _running(rig, wait_until)
    before = rig.sup.get_gains()
    for bad in ({"kv": -5}, {"tau_max": math.nan}, {"nonsense": 1}, {"lambda": "a,b"}):
        with pytest.raises(CommandError) as exc:
            rig.sup.set_gains(bad)
        assert "\n" not in str(exc.value)
    assert rig.sup.get_gains() == before
    assert rig.sup.state is State.RUNNING
    new = rig.sup.set_gains({"kv": 60})
    assert new["kv"] == [60.0, 60.0]
    rig.run_for(0.2)
    assert rig.sup.state is State.RUNNING
    rig.sup.stop()
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE


def test_tracking_error_fault(make_rig, wait_until):
    # No fix gate: the test pushes the estimate 0.5 m off with fixes the gate
    # would refuse as outliers (tests/supervisor/test_inputs_gated.py).
    rig = make_rig(sections={"limits": {"tracking_error_max_m": 0.05},
                             "estimation": {"fix_gate_sigma": 0.0}})
    _running(rig, wait_until, {"type": "line", "length_m": 20.0, "v_max_mps": 1.0})
    # push the estimate off the path: a burst of fixes 0.5 m to the side
    for _ in range(40):
        rig.sup.position_fix(rig.sup.estimator.x_m, 0.5, rig.clock(), 0.001)
        rig.run_for(0.005)
    f = _assert_safe(rig, wait_until, FaultCode.TRACKING_ERROR)
    assert "pose error" in f.reason


def test_weight_norm_fault(make_rig, wait_until):
    rig = make_rig(sections={"controller": {"gains": {"w_max": 0, "kappa": 0}},
                             "limits": {"weight_norm_max": 0.01}})
    _running(rig, wait_until, {"type": "line", "length_m": 20.0, "v_max_mps": 1.0})
    f = _assert_safe(rig, wait_until, FaultCode.WEIGHT_NORM)
    assert "weight norm" in f.reason


def test_overrun_streak(make_rig, wait_until):
    """Deadlines missed on purpose (lockstep injects them; a machine's load
    never decides a test): four in a row are tolerated, the fifth faults."""
    rig = make_rig(sections={"loop": {"overrun_streak_limit": 5}})
    _running(rig, wait_until)
    rig.ls.step(4, late=True)
    rig.ls.step(1)
    assert rig.sup.state is State.RUNNING
    assert rig.sup.loop.telemetry.overruns == 4
    rig.ls.step(5, late=True)
    f = _assert_safe(rig, wait_until, FaultCode.OVERRUN_STREAK)
    assert "5 consecutive loop deadlines missed" in f.reason


def test_estop_and_reset(make_rig, wait_until, protocol):
    rig = make_rig(protocol=protocol)
    _running(rig, wait_until)
    assert rig.sup.estop()["state"] == "estop"
    if protocol == "cia402":
        # quick stop (controlword 0x02): the drives brake on their ramp (0x605A)
        # and end in switch on disabled with zero torque
        wait_until(lambda: all(d.state().controlword == 0x02 and d.torque_command() == 0.0 and
                               d.state().drive_state.value == "switch on disabled"
                               for d in rig.robot.drives), 2.0, what="quick stop done")
    else:
        wait_until(lambda: all(ODriveError.ESTOP_REQUESTED in d.state().active_errors
                               for d in rig.robot.drives), 2.0, what="drive Estop latched")
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
    with pytest.raises(CommandError, match="reset"):
        rig.sup.start(LONG_LINE)
    _reset_once_at_rest(rig)
    assert rig.sup.state is State.IDLE
    wait_until(lambda: rig.ready() and not rig.sup.loop.left.errors, 3.0)
    rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None


def test_stop_decelerates_along_path(make_rig, wait_until, protocol):
    rig = make_rig(protocol=protocol)
    _running(rig, wait_until, {"type": "line", "length_m": 20.0, "v_max_mps": 0.8,
                               "d_max_mps2": 0.5})
    wait_until(lambda: rig.sup.loop.telemetry.ref_v_mps > 0.79, 5.0, what="cruise")
    x0 = rig.robot.truth()["x_m"]
    rig.sup.stop()
    assert rig.sup.state is State.STOPPING
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None
    tr = rig.robot.truth()
    travelled = tr["x_m"] - x0
    # v^2 / 2d = 0.64 m, plus the 10 ms lead at 0.8 m/s; generous band
    assert 0.45 < travelled < 0.9, travelled
    assert abs(tr["y_m"]) < 0.03 and abs(tr["v_mps"]) < 0.05


def test_velocity_mode_with_timeout(make_rig, wait_until):
    rig = make_rig()
    wait_until(lambda: rig.ready(), 5.0)
    rig.sup.set_velocity(0.4, 0.2, timeout_s=0.8)
    assert rig.wait_state(State.RUNNING, 5.0) is State.RUNNING
    wait_until(lambda: abs(rig.robot.truth()["v_mps"] - 0.4) < 0.05, 3.0, what="at 0.4 m/s")
    with pytest.raises(CommandError):
        rig.sup.start(LONG_LINE)  # busy
    with pytest.raises(CommandError):
        rig.sup.set_velocity(5.0, 0.0)  # beyond v_max
    wait_until(lambda: rig.sup.status()["velocity_command_timed_out"], 3.0, what="timeout")
    wait_until(lambda: abs(rig.robot.truth()["v_mps"]) < 0.03, 3.0, what="ramped to rest")
    assert rig.sup.state is State.RUNNING  # holds, still armed
    rig.sup.set_velocity(-0.2, 0.0, timeout_s=0)
    wait_until(lambda: rig.robot.truth()["v_mps"] < -0.15, 3.0, what="reversing")
    rig.sup.stop()
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None


def test_weights_checkpoint_and_restore(make_rig, wait_until, tmp_path):
    rig = make_rig()
    rig.drive_and_measure({"type": "line", "length_m": 1.0})
    path = rig.sup.cfg.weights_path
    wait_until(lambda: path.exists(), 3.0, what="checkpoint on stop")
    w = rig.sup.controller.get_weights()
    assert np.linalg.norm(w) > 0
    rig.sup.close()
    rig2 = make_rig()
    assert rig2.sup.weights_restored, rig2.sup.weights_note
    np.testing.assert_allclose(rig2.sup.controller.get_weights(), w)
    # a file for another network is refused with a reason, weights stay zero
    rig3 = make_rig(sections={"rbf": {"levels": 3}})
    assert not rig3.sup.weights_restored
    assert "refusing" in rig3.sup.weights_note or "nodes" in rig3.sup.weights_note
    assert np.linalg.norm(rig3.sup.controller.get_weights()) == 0
    kept = list(path.parent.glob("weights.msgpack.rejected-*"))
    assert len(kept) == 1 and not path.exists()  # moved aside, not overwritten later
    with pytest.raises(CommandError, match="plain file name"):
        rig3.sup.load_weights(str(kept[0]))  # a path, not a name
    with pytest.raises(CommandError, match="refusing|nodes"):
        rig3.sup.load_weights(kept[0].name)
    out = rig3.sup.save_weights("other.msgpack")
    assert (path.parent / "other.msgpack").exists() and out["weight_norm"] == 0.0
