"""clear_errors (issue 12, item 6): a drive error latched while IDLE refuses
arming; reset() in IDLE (issue 11, item 5) and clear_errors both clear it,
and clear_errors is refused while driving."""

import pytest

from slipd.safety import State
from slipd.supervisor import CommandError


def test_clear_errors_lets_an_idle_robot_arm_again(make_rig):
    rig = make_rig()
    sup = rig.sup
    rig.wait_until(rig.ready, 5.0, what="ready")
    rig.robot.force_drive_error(0, "DRV_FAULT")
    rig.wait_until(lambda: sup.loop.left.errors, 1.0, what="error heard")
    with pytest.raises(CommandError, match="DRV_FAULT"):
        sup.start({"type": "line", "length_m": 0.5})
    assert sup.reset() == {"state": "idle", "cleared": ["left"]}
    rig.wait_until(lambda: not sup.loop.left.errors, 1.0, what="error cleared by reset")
    rig.robot.force_drive_error(0, "DRV_FAULT")
    rig.wait_until(lambda: sup.loop.left.errors, 1.0, what="error heard again")
    out = sup.clear_errors()
    assert out["state"] == "idle" and list(out["cleared"]) == ["left"]
    rig.wait_until(lambda: not sup.loop.left.errors, 1.0, what="error cleared")
    sup.start({"type": "line", "length_m": 0.5})
    rig.wait_state(State.RUNNING, 5.0)
    with pytest.raises(CommandError, match="stop first"):
        sup.clear_errors()
    assert rig.wait_state({State.IDLE, State.FAULT}, 10.0) is State.IDLE, sup.fault
