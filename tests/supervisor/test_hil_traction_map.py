"""The traction map in the daemon, lockstep HIL on ``ice-patch`` (dry, ice at
x in [2, 3] m): the map holds only what a slide measured or the wheels showed.

Two lines in one daemon: 2.2 m (its stop ends on the ice and slides), then
5 m from there (it accelerates across the rest of the strip, sliding, and on
over dry floor). The map used to be written wherever the traction estimate's
confidence was still >= 0.5, which fades over ~2 s after a slide: measured,
the dry cells at x 3.00 and 3.25 m held the ice's mu 0.049 and 0.054
(confidence 1.0; the issue's run listed dry cells 3.0-4.5 m at 0.067-0.089).
Now only the strip's cells (x 2.0 and 2.5 m, mu 0.04-0.05) are written.

A map remembering ice where the floor is dry (restored from the state
directory) recovers where the wheels show the grip: accelerating over it at
1 m/s^2 shows 0.09-0.14, which raises the cells to it (or forgets them, at
twice the remembered value).
"""

from __future__ import annotations

from slipd.safety import State
from slipd.traction_map import TractionMap

ROBOT = {"encoder_period_s": 0.002}
SECTIONS = {"governor": {"enabled": True, "probing": True}, "state": {"restore_weights": False},
            "limits": {"tracking_error_max_m": 5.0, "heading_error_max_rad": 1.5}}


def _drive(rig, wait_until, spec, timeout=40.0):
    sup = rig.sup
    wait_until(rig.ready, 5.0, what="drives and IMU heard from")
    sup.start(dict(spec))
    t0 = rig.clock()
    while sup.state in (State.ARMING, State.RUNNING, State.STOPPING):
        assert rig.clock() - t0 < timeout, f"did not end within {timeout} s"
        rig.run_for(0.01)
    rig.run_for(0.5)
    assert sup.fault is None, sup.fault
    # The next line arms only once the robot stands (a stop on ice can end
    # with the robot still creeping a few mm/s).
    t1 = rig.clock()
    while sup.loop.moving_s() is not None:
        assert rig.clock() - t1 < 3.0, "the robot did not come to stand within 3 s"
        rig.run_for(0.01)
    print(f"stood {rig.clock() - t1:.2f} s after the stop's 0.5 s")


def test_map_holds_the_ice_and_not_the_dry_floor_after_it(make_rig, wait_until):
    rig = make_rig("ice-patch", sections=SECTIONS, robot_kwargs=ROBOT)
    _drive(rig, wait_until, {"type": "line", "length_m": 2.2})
    _drive(rig, wait_until, {"type": "line", "length_m": 5.0})
    assert rig.robot.truth()["x_m"] > 7.0
    cells = rig.sup.traction_map.cells(rig.clock())
    print("ice-patch map:", [(round(x, 2), round(y, 2), round(mu, 3)) for x, y, mu, _ in cells])
    ice = [c for c in cells if 2.0 <= c[0] < 3.0]
    assert ice and max(c[2] for c in ice) < 0.15       # the strip, measured
    assert not [c for c in cells if c[0] >= 3.0]       # nothing on the dry floor past it
    assert not [c for c in cells if c[0] + 0.25 <= 2.0 - 0.25]  # nor before it


def test_a_cell_that_shows_grip_recovers(make_rig, wait_until, tmp_path):
    # The state directory make_rig uses: a map that remembers ice on the dry
    # floor where the robot will accelerate.
    bad = TractionMap(cell_m=0.25)
    for x in (0.1, 0.35, 0.6):
        bad.observe(x, 0.0, 0.07, t_s=0.0)
    state = tmp_path / "state"
    state.mkdir()
    bad.save(state / "traction_map.msgpack", t_s=0.0)
    rig = make_rig("floor-a", sections=SECTIONS, robot_kwargs=ROBOT)
    assert "restored traction map" in rig.sup.traction_map_note
    _drive(rig, wait_until, {"type": "line", "length_m": 2.0})
    left = rig.sup.traction_map.cells(rig.clock())
    print("recovered:", [(round(x, 2), round(mu, 3)) for x, _, mu, _ in left])
    # Every cell the robot accelerated over was raised to the grip shown
    # there (or forgotten, at twice the remembered value or more).
    assert all(mu > 0.08 for _, _, mu, _ in left), left
    assert any(mu >= 0.1 for _, _, mu, _ in left) or len(left) < 3, left
