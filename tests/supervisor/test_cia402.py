"""CiA 402 drives under the daemon, in lockstep (virtual CiA 402 nodes on the
in-process bus): one dual-channel node, the drive's own braking when the
host dies, heartbeat loss, bad statuswords and EMCY while driving, refused
configurations. (The tracking, fault and governor tests shared with the
ODrive take the ``protocol`` fixture: test_hil_tracking, test_hil_faults,
test_hil_governor.)"""

from __future__ import annotations

import hashlib
import math
import threading

import numpy as np
import pytest

from firmware_io.cia402.codec import DriveState
from hil.lockstep import lockstep_rig
from slipd import config
from slipd.safety import FaultCode, State
from slipd.supervisor import CommandError

LINE = {"type": "line", "length_m": 2.0}
LONG = {"type": "line", "length_m": 20.0, "v_max_mps": 1.0}


def _track(ls, spec, wait_ready=True):
    if wait_ready:
        ls.wait_ready()
    ls.sup.start(spec)
    ls.wait_state({State.RUNNING, State.FAULT}, 2.0)
    errs = []
    while ls.sup.state in (State.RUNNING, State.STOPPING, State.ARMING):
        tel, tr = ls.sup.loop.telemetry, ls.robot.truth()
        errs.append(math.hypot(tr["x_m"] - tel.ref_x_m, tr["y_m"] - tel.ref_y_m))
        ls.run_for(0.01)
    return max(errs), math.sqrt(sum(e * e for e in errs) / len(errs))


def _zero_torque(ls):
    return all(d.torque_command() == 0.0 for d in ls.robot.drives)


def _recorded_run() -> str:
    with lockstep_rig("floor-a", seed=3, protocol="cia402") as ls:
        assert threading.enumerate() == before, "a thread runs in the lockstep rig"
        _track(ls, {"type": "line", "length_m": 1.0})
        rec = ls.sup.recorder.snapshot(30.0)
        h = hashlib.sha256()
        for name in sorted(rec):
            h.update(name.encode())
            h.update(np.ascontiguousarray(rec[name]).tobytes())
        return h.hexdigest()


before: list = []


def test_two_cia402_runs_are_bit_identical_and_run_no_thread():
    """No canopen Notifier, no periodic-send heartbeat thread, no SDO wait
    on the wall clock: the same scenario gives the same flight record."""
    before[:] = threading.enumerate()
    assert _recorded_run() == _recorded_run()


def test_one_dual_channel_node_drives_both_wheels():
    with lockstep_rig("floor-a", seed=2, protocol="cia402",
                      robot_kwargs={"cia402_nodes": ((1, 0), (1, 1))}) as ls:
        assert len(ls.robot.cia402) == 1
        d = ls.sup.cfg.drives
        assert (d.left_node_id, d.left_axis, d.right_node_id, d.right_axis) == (1, 0, 1, 1)
        max_err, rms = _track(ls, LINE)
        print(f"dual-channel node, floor-a 2 m line: max {max_err * 1e3:.2f} mm, "
              f"rms {rms * 1e3:.2f} mm")
        assert ls.sup.fault is None and max_err < 0.008  # test_hil_tracking's bound
        ls.step(2)
        assert _zero_torque(ls)


def test_the_drive_brakes_by_itself_when_the_host_dies():
    """The host stops (no SYNC, no heartbeat): the drives' consumer
    heartbeat (0x1016, 0.2 s) raises EMCY 0x8130, their fault reaction
    (0x605E = 2) brakes on the quick-stop ramp, then torque is off."""
    with lockstep_rig("floor-a", seed=2, protocol="cia402") as ls:
        ls.wait_ready()
        ls.sup.start(LONG)
        ls.run_until(lambda: ls.robot.truth()["v_mps"] > 0.9, 5.0, "at speed")
        v0 = ls.robot.truth()["v_mps"]
        t0 = ls.clock()
        x0 = ls.robot.truth()["x_m"]
        for _ in range(3000):  # the robot alone: slipd is dead
            ls.clock.advance_ns(1_000_000)
            ls.robot.step()
            if abs(ls.robot.truth()["v_mps"]) < 0.01 and _zero_torque(ls):
                break
        t_stop = ls.clock() - t0
        d_stop = ls.robot.truth()["x_m"] - x0
        print(f"host dead at {v0:.2f} m/s: at rest after {t_stop:.2f} s, {d_stop:.2f} m")
        assert abs(ls.robot.truth()["v_mps"]) < 0.01 and _zero_torque(ls)
        assert all(d.state().drive_state is DriveState.FAULT for d in ls.robot.drives)
        assert all("heartbeat 0x77F lost" in d.state().fault_reason for d in ls.robot.drives)
        # 0.2 s of consumer time, then a braking ramp at the drive's max torque
        assert 0.2 <= t_stop < 0.7 and d_stop < 0.6


def test_drive_heartbeat_loss_faults_within_the_consumer_time():
    with lockstep_rig("floor-a", seed=2, protocol="cia402") as ls:
        ls.wait_ready()
        ls.sup.start(LONG)
        ls.wait_state(State.RUNNING)
        ls.run_for(0.2)
        node = ls.robot.drives[0].node
        node._set(0x1017, 0)  # the node stops its heartbeat; PDOs go on
        last_hb = ls.clock() - ls.sup.drivers[0].snapshot().ages["nmt_heartbeat"]
        ls.wait_state(State.FAULT, 1.0)
        f = ls.sup.fault
        assert f.code is FaultCode.DRIVE_HEARTBEAT_STALE and "0x701" in f.reason
        late = f.t_s - last_hb
        assert 0.35 < late <= 0.35 + 0.0011, late  # consumer time + one cycle
        # the host commands none at once; the drives brake on their quick stop, then off
        assert ls.sup.status()["torque"]["tau_nm"] == [0.0, 0.0]
        ls.step(2)
        assert all(d.state().controlword == 0x02 for d in ls.robot.drives)
        ls.run_until(lambda: _zero_torque(ls), 0.5, "torque off after the quick stop")


@pytest.mark.parametrize(("inject", "code", "words"), [
    (lambda n: n.force_statusword(0, 0x0001), FaultCode.CIA402_STATUSWORD_INVALID,
     "0x0001 (undefined state coding)"),
    (lambda n: n.force_statusword(0, 0x0008 | 0x0200), FaultCode.DRIVE_ERROR, "(fault)"),
    (lambda n: n.emcy_storm(40), FaultCode.CIA402_EMCY_STORM, "EMCY storm"),
    (lambda n: n.send_emcy(0x3220), FaultCode.DRIVE_ERROR,
     "EMCY 0x3220 (voltage: DC link under-voltage)"),
])
def test_bad_drive_reports_while_driving_fault_with_torque_off(inject, code, words):
    with lockstep_rig("floor-a", seed=2, protocol="cia402") as ls:
        ls.wait_ready()
        ls.sup.start(LONG)
        ls.wait_state(State.RUNNING)
        ls.run_for(0.3)
        inject(ls.robot.drives[0].node)
        t = ls.clock()
        ls.wait_state(State.FAULT, 0.01)
        f = ls.sup.fault
        assert f.code is code and words in f.reason and "left drive" in f.reason, f
        assert f.t_s - t <= 0.0021  # two cycles: the frame, then the check
        ls.run_for(0.5)
        assert _zero_torque(ls)
        # the left drive was told to shut down (torque off), the right as well
        assert all(d.state().target_permille == 0 for d in ls.robot.drives)


def test_a_drive_without_torque_modes_cannot_start():
    with lockstep_rig("floor-a", seed=2, protocol="cia402",
                      robot_kwargs={"cia402_modes": 0x0101}) as ls:  # pp and csv only
        ls.run_for(0.1)
        with pytest.raises(CommandError, match="cannot arm: left drive: node 1 offers no torque "
                                               r"mode: supported drive modes 0x00000101"):
            ls.sup.start(LINE)
        assert ls.sup.state is State.IDLE and _zero_torque(ls)


def test_profile_torque_drive_tracks_as_well():
    """Profile torque (4) ramps the target at the torque slope 0x6087, which
    slipd sets from limits.torque_rate_max_nm_per_s (400 N m/s at the wheel,
    20 N m/s at the motor: 40000 per mille of the 0.5 N m rated torque per
    second). The virtual drive ramps at it; the line holds the CST bound."""
    with lockstep_rig("floor-a", seed=2, protocol="cia402",
                      robot_kwargs={"cia402_modes": 0x0008}) as ls:  # profile torque only
        assert [d.mode.value for d in ls.sup.drivers] == [4, 4]
        assert [d.torque_slope for d in ls.sup.drivers] == [40_000, 40_000]
        assert [n.cached_int(0x6087) for n in ls.robot.cia402.values()] == [40_000, 40_000]
        max_err, rms = _track(ls, LINE)
        print(f"profile torque, floor-a 2 m line: max {max_err * 1e3:.2f} mm, "
              f"rms {rms * 1e3:.2f} mm")
        assert ls.sup.fault is None and max_err < 0.008
    # the slope is the daemon's: a gentler rate limit is a gentler drive ramp
    with lockstep_rig("floor-a", seed=2, protocol="cia402",
                      robot_kwargs={"cia402_modes": 0x0008},
                      sections={"limits": {"torque_rate_max_nm_per_s": 100.0}}) as ls:
        assert [n.cached_int(0x6087) for n in ls.robot.cia402.values()] == [10_000, 10_000]


def test_a_silent_node_at_start_up_is_named_and_refused():
    with lockstep_rig("floor-a", seed=2, protocol="cia402",
                      sections={"drives": {"right_node_id": 9}}) as ls:
        ls.run_for(0.2)
        assert "node 9 did not answer (SDO read of 0x1000" in ls.sup.drivers[1].config_error
        with pytest.raises(CommandError, match="cannot arm: right drive: node 9 did not answer"):
            ls.sup.start(LINE)


@pytest.mark.parametrize(("rate", "bitrate", "ok"), [
    (1000.0, 1_000_000, True), (500.0, 500_000, True), (2000.0, 1_000_000, False),
    (1000.0, 500_000, False)])
def test_bus_budget_refuses_more_than_90_percent(rate, bitrate, ok):
    doc = {"drives": {"protocol": "cia402", "left_node_id": 1, "right_node_id": 2},
           "loop": {"rate_hz": rate}, "can": {"bitrate": bitrate}}
    if ok:
        config.from_dict(doc)
        return
    with pytest.raises(config.ConfigError, match=r"needs 1[0-9][0-9] % of a .* bus .* more "
                                                 r"than 90 % is refused"):
        config.from_dict(doc)


def test_the_start_does_not_depend_on_the_drives_arming_latency():
    """A CiA 402 node arms in 3 ms, an ODrive with a 5 ms heartbeat about as
    fast; without [drives] arm_settle_s both started the motion on estimators
    reset a moment before and the floor-c line's error grew from ~5 to 7.8 mm
    (over test_hil_tracking's 6 mm). With it both give the same figure."""
    spec = {"type": "line", "length_m": 1.0, "v_max_mps": 0.5, "a_max_mps2": 0.3,
            "d_max_mps2": 0.3}
    with lockstep_rig("floor-c", seed=1, protocol="cia402") as ls:
        cia, _ = _track(ls, spec)
    with lockstep_rig("floor-c", seed=1, robot_kwargs={"heartbeat_period_s": 0.005}) as ls:
        odrive_fast, _ = _track(ls, spec)
    print(f"floor-c line max error: cia402 {cia * 1e3:.2f} mm, ODrive arming as fast "
          f"{odrive_fast * 1e3:.2f} mm")
    assert abs(cia - odrive_fast) < 0.0005
    assert max(cia, odrive_fast) < 0.006


def test_a_node_that_rebooted_is_configured_again_before_the_next_start():
    import can

    with lockstep_rig("floor-a", seed=2, protocol="cia402") as ls:
        ls.wait_ready()
        bus = can.Bus(interface="virtual", channel=ls.sup.cfg.can.channel)
        try:  # NMT reset node (0x81) for node 2, as a supply dip would
            bus.send(can.Message(arbitration_id=0x000, data=[0x81, 2], is_extended_id=False))
        finally:
            bus.shutdown()
        right = ls.sup.drivers[1]
        ls.run_until(lambda: right.node.reboots == 1, 0.1, "boot-up seen")
        assert right.arm_problem() == "CiA 402 node 2 is not configured (it rebooted)"
        # the supervisor's housekeeping (every 50 ms, off the loop) configures it again
        ls.run_until(lambda: right.node.configured, 0.06, "configured again")
        max_err, _ = _track(ls, {"type": "line", "length_m": 0.5})
        assert right.node.configured and ls.sup.fault is None and max_err < 0.008


def test_another_master_may_produce_the_sync():
    """[drives] sync_producer = false: slipd sends no SYNC (0x080) and the
    drives run on the SYNC of another master, here one frame per period
    from a second handle on the bus, sent before the robot's step as slipd's
    own would be at the end of its cycle."""
    import can

    with lockstep_rig("floor-a", seed=3, protocol="cia402",
                      sections={"drives": {"sync_producer": False}}) as ls:
        master = can.Bus(interface="virtual", channel=ls.sup.cfg.can.channel)
        robot_step = ls.robot.step

        def step_after_sync():
            master.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
            robot_step()

        ls.robot.step = step_after_sync
        try:
            max_err, rms = _track(ls, LINE)
        finally:
            master.shutdown()
        net = ls.sup._cia402.net
        assert not net.sync_producer and net.syncs_sent == 0
        assert ls.sup.fault is None, ls.sup.fault
        assert max_err < 0.008 and rms < 0.004, (max_err, rms)   # test_hil_tracking's bound


def test_without_any_sync_the_drives_are_never_ready():
    """No SYNC from anyone: the synchronous TPDOs never come, so the daemon
    never hears the drives and refuses to start, with torque never sent."""
    with lockstep_rig("floor-a", seed=3, protocol="cia402",
                      sections={"drives": {"sync_producer": False}}) as ls:
        ls.run_for(1.0)
        assert not ls.drives_ready()
        with pytest.raises(CommandError):
            ls.sup.start(LINE)
        assert _zero_torque(ls)


def test_an_rpm_drive_tracks_as_the_increments_drive():
    """A drive reporting velocity 0x606C in rpm (its SI unit velocity 0x60A9
    0x00B44700, as an EPOS4's default) or in 0.001 rpm, with [drives]
    velocity_unit set to match or read from the drive: the same line, the
    same bound as the increments/s drive (test_hil_tracking's 8 mm / 4 mm).
    1 rpm is 1/60 motor rev/s (0.33 mm/s at the rim through 20:1), 136 times
    coarser than 8192 increments/s; measured (seed 2): max / rms 4.6505 /
    1.9236 mm (increments/s), 4.6498 / 1.9240 (rpm), 4.6507 / 1.9234 (0.001
    rpm): within a micrometre of each other."""
    figures = {}
    for drive_unit, host_unit in (("increments_per_s", "increments_per_s"), ("rpm", "rpm"),
                                  ("0.001rpm", "from_drive")):
        with lockstep_rig("floor-a", seed=2, protocol="cia402",
                          robot_kwargs={"cia402_velocity_unit": drive_unit},
                          sections={"drives": {"velocity_unit": host_unit}}) as ls:
            assert [d.velocity_unit for d in ls.sup.drivers] == [drive_unit] * 2
            max_err, rms = _track(ls, LINE)
            assert ls.sup.fault is None, ls.sup.fault
            figures[drive_unit] = (max_err, rms)
            ls.step(2)
            assert _zero_torque(ls)
    print("floor-a 2 m line, max / rms error: " + ", ".join(
        f"{u} {m * 1e3:.4f} / {r * 1e3:.4f} mm" for u, (m, r) in figures.items()))
    for max_err, rms in figures.values():
        assert max_err < 0.008 and rms < 0.004
    base = figures["increments_per_s"][0]
    assert all(abs(m - base) < 0.0005 for m, _ in figures.values())


def test_a_velocity_unit_the_drive_contradicts_cannot_start():
    """The drives report rpm (0x60A9 = 0x00B44700); the configuration says
    increments/s, which would read the wheel speeds 136 times too small: the
    start is refused with the one line, and no torque is ever sent."""
    with lockstep_rig("floor-a", seed=2, protocol="cia402",
                      robot_kwargs={"cia402_velocity_unit": "rpm"}) as ls:
        ls.run_for(0.2)
        with pytest.raises(CommandError, match=r"cannot arm: left drive: node 1: \[drives\] "
                                               r"velocity_unit = increments_per_s, but the "
                                               r"drive's SI unit velocity 0x60A9 is 0x00B44700 "
                                               r"\(rpm\)"):
            ls.sup.start(LINE)
        assert ls.sup.state is State.IDLE and _zero_torque(ls)
        assert all(d.state().drive_state is DriveState.SWITCH_ON_DISABLED
                   for d in ls.robot.drives)


def _at_speed_then_category_0(ls):
    """At 1 m/s on LONG, then a host fault of category 0 (WEIGHT_NORM, [stop]
    weights = 0): (time, x, y, heading) when it was raised."""
    ls.wait_ready()
    ls.sup.start(LONG)
    ls.run_until(lambda: ls.robot.truth()["v_mps"] > 0.995, 10.0, "at 1 m/s")
    tr = ls.robot.truth()
    at = (ls.clock(), tr["x_m"], tr["y_m"], tr["theta_rad"])
    ls.sup.loop.raise_fault(FaultCode.WEIGHT_NORM, "category 0 roll-out measurement")
    assert ls.sup.state is State.FAULT
    return at


def test_a_category_0_fault_brakes_on_the_drives_quick_stop():
    """A host fault of category 0 on CiA 402 nodes is the nodes' quick stop
    (controlword 0x02; 0x605A = 2: the drive's quick-stop ramp, then switch
    on disabled by itself): the drive brakes the wheel, then its torque is
    off. Plain disabling (what an ODrive's idle is) lets the robot coast.
    Measured (lockstep, floor-a, seed 2, from 1 m/s): quick stop under 0.05
    m/s after 0.14 s and 0.074 m, heading within 0.04 degrees, drives'
    torque off 0.205 s after the fault; disabled instead: 0.95 m after 1 s
    at 0.93 m/s, 8.4 m after 20 s at 0.06 m/s (docs/real-robot.md)."""
    with lockstep_rig("floor-a", seed=2, protocol="cia402") as ls:
        t0, x0, _, th0 = _at_speed_then_category_0(ls)
        ls.step(2)
        nodes = [d.state() for d in ls.robot.drives]
        assert all(s.controlword == 0x02 for s in nodes)
        assert all(s.drive_state is DriveState.QUICK_STOP_ACTIVE for s in nodes)
        assert all(s.torque_command_nm < 0.0 for s in nodes)  # braking, against the motion
        assert ls.sup.status()["torque"]["tau_nm"] == [0.0, 0.0]  # the host commands none
        ls.run_until(lambda: abs(ls.robot.truth()["v_mps"]) < 0.05, 0.5, "braked")
        tr = ls.robot.truth()
        t_brake, d_brake = ls.clock() - t0, tr["x_m"] - x0
        ls.run_until(lambda: _zero_torque(ls), 0.5, "torque off")
        t_off = ls.clock() - t0
        print(f"category 0 quick stop from 1 m/s, floor-a: under 0.05 m/s after {t_brake:.3f} s, "
              f"{d_brake:.3f} m, heading {math.degrees(tr['theta_rad'] - th0):.3f} deg; "
              f"torque off after {t_off:.3f} s")
        assert t_brake < 0.25 and d_brake < 0.12 and t_off < 0.3
        assert abs(tr["theta_rad"] - th0) < math.radians(0.5)
        assert all(d.state().drive_state is DriveState.SWITCH_ON_DISABLED for d in ls.robot.drives)
        ls.run_for(0.2)
        assert _zero_torque(ls)  # and it stays off
        # reset (once the at-rest test says the robot stands) and a new start:
        # the latched quick stop does not hold the drives
        ls.run_until(lambda: ls.sup.loop.moving_s() is None, 5.0, "standing")
        assert ls.sup.reset()["state"] == "idle"
        _track(ls, {"type": "line", "length_m": 0.3})
        assert ls.sup.fault is None
    with lockstep_rig("floor-a", seed=2, protocol="cia402") as ls:
        for d in ls.sup.drivers:
            d.fault_stop = d.disarm  # the drive only disabled: it coasts
        t0, x0, _, _ = _at_speed_then_category_0(ls)
        ls.run_for(1.0)
        tr = ls.robot.truth()
        print(f"category 0 by disabling only: {tr['x_m'] - x0:.3f} m after 1 s, still at "
              f"{tr['v_mps']:.3f} m/s")
        assert _zero_torque(ls) and tr["v_mps"] > 0.9 and tr["x_m"] - x0 > 0.9


@pytest.mark.parametrize("max_s", [5.0, 0.05])
def test_a_drive_holding_its_quick_stop_is_disabled_at_rest_or_after_max_duration(max_s):
    """0x605A = 6: the drive brakes and stays in quick stop active. slipd
    sends disable voltage (transition 12) once the motor is at rest, or after
    [stop] max_duration_s at the latest: the stop ends with torque off."""
    with lockstep_rig("floor-a", seed=2, protocol="cia402",
                      sections={"drives": {"quick_stop_option": 6},
                                "stop": {"max_duration_s": max_s},
                                "limits": {"stop_settle_s": min(0.3, max_s)}}) as ls:
        assert [n.cached_int(0x605A) for n in ls.robot.cia402.values()] == [6, 6]
        t0, _, _, _ = _at_speed_then_category_0(ls)
        ls.step(2)
        assert all(d.state().drive_state is DriveState.QUICK_STOP_ACTIVE for d in ls.robot.drives)
        ls.run_until(lambda: all(d.state().drive_state is DriveState.SWITCH_ON_DISABLED
                                 for d in ls.robot.drives), 1.0, "disabled")
        t_off, v = ls.clock() - t0, ls.robot.truth()["v_mps"]
        assert _zero_torque(ls) and all(d.state().controlword == 0x00 for d in ls.robot.drives)
        if max_s < 1.0:  # cut short while still moving: after max_duration_s, one SYNC later
            assert max_s <= t_off <= max_s + 0.005 and v > 0.2, (t_off, v)
        else:  # at rest: the drive's ramp ended it
            assert t_off < 0.3 and abs(v) < 0.05, (t_off, v)


def test_on_ice_the_quick_stop_stops_the_wheels_not_the_robot():
    """floor-c (mu 0.05): the drive's ramp (here at its max torque 0x6072)
    stops the motor in 0.055 s, the wheels slide, and the drive, at rest as
    far as it can see, disables: the robot rolls on. Measured (seed 2, from
    1 m/s): torque off 0.055 s after the fault, 0.79 m in the first second,
    still at 0.61 m/s (5.2 m in 20 s; disabled only: 7.8 m)."""
    with lockstep_rig("floor-c", seed=2, protocol="cia402") as ls:
        t0, x0, _, _ = _at_speed_then_category_0(ls)
        ls.run_until(lambda: _zero_torque(ls), 0.2, "torque off")
        t_off = ls.clock() - t0
        ls.run_for(1.0 - t_off)
        tr = ls.robot.truth()
        print(f"category 0 quick stop from 1 m/s on floor-c: torque off after {t_off:.3f} s; "
              f"{tr['x_m'] - x0:.3f} m after 1 s, still at {tr['v_mps']:.3f} m/s")
        assert t_off < 0.1 and 0.4 < tr["v_mps"] < 0.8
        assert all(d.state().drive_state is DriveState.SWITCH_ON_DISABLED for d in ls.robot.drives)
