"""The control socket's `odometry`: the status fields a base controller
publishes at 50 Hz, agreeing with `status`, open to status-only peers."""

from __future__ import annotations

import pytest

from hil.lockstep import heard_from, lockstep_rig
from slipd.control.client import ControlClient
from slipd.control.handler import CommandHandler
from slipd.control.server import ControlServer
from slipd.supervisor import CommandError


def test_odometry_agrees_with_status(tmp_path):
    with lockstep_rig("floor-a", seed=2, state_dir=str(tmp_path / "state")) as ls:
        sup = ls.sup
        ls.run_until(lambda: heard_from(sup), 5.0, "drives heard from")
        sup.set_velocity(0.3, 0.2, timeout_s=0)
        ls.run_for(1.0)
        # the ODrives' own accessor answers odometry, not their whole snapshot
        assert all(callable(getattr(d, "wheel_angle_rad", None)) for d in sup.drivers)
        path = tmp_path / "slipd.sock"
        server = ControlServer(path, CommandHandler(sup, (CommandError,))).start()
        try:
            with ControlClient(str(path), timeout_s=5.0) as c:  # the public socket
                o = c.call("odometry")
                s = c.call("status")
        finally:
            server.stop()
    assert set(o) == {"state", "t_s", "pose", "velocity", "wheels", "drives", "torque"}
    assert o["state"] == s["state"] == "running"
    assert o["t_s"] == s["t_s"]  # the rig did not step between the two
    assert o["pose"] == s["pose"]
    assert o["velocity"]["v_mps"] == s["velocity"]["v_mps"] == pytest.approx(0.3, abs=0.05)
    assert o["wheels"]["nu_mps"] == s["wheels"]["nu_mps"]
    # the accessor's angle is the snapshot's (status), to the bit
    assert [d["wheel_angle_rad"] for d in o["drives"]] == \
        [d["wheel_angle_rad"] for d in s["drives"]]
    assert all(a > 0 for a in (d["wheel_angle_rad"] for d in o["drives"]))
    assert o["torque"]["tau_nm"] == s["torque"]["tau_nm"]
