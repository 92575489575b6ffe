"""How far an ODrive robot rolls after a category 0 stop: the drives idle,
nothing brakes the wheels, and the robot coasts until its rolling
resistance has taken its speed.

Each case runs the daemon in lockstep against the virtual robot
(hil.lockstep): a straight line at ``v0`` on the floor, an estop once the
robot cruises (every category 0 fault ends the same way: torque zero, drives
idle), then simulated time until the daemon's at-rest test says the robot
stands (the one a controlled stop ends on, and reset and start wait for).
It reports the distance and time rolled (the virtual robot's true pose), the
drift off the line, the heading change, and what "last stop" in slipctl
status said. Deterministic: the rig's seed, simulated time only.

``python bench/rollout.py [--v0 1.0] [--floors floor-a floor-c] [--json FILE]``
prints the table docs/real-robot.md section 7 quotes;
tests/supervisor/test_rollout_doc.py checks the guide's floor-a figures
against a run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import Any

from hil.lockstep import lockstep_rig

LINE_M = 80.0
MAX_ROLL_S = 120.0


def measure_rollout(floor: str, v0_mps: float = 1.0, seed: int = 1) -> dict[str, Any]:
    """One category 0 stop at ``v0_mps`` on ``floor``: figures in SI units."""
    with lockstep_rig(floor, seed=seed) as ls:
        sup, robot = ls.sup, ls.robot
        ls.wait_ready(5.0)
        sup.start({"type": "line", "length_m": LINE_M, "v_max_mps": v0_mps})
        ls.run_until(lambda: robot.truth()["v_mps"] > 0.98 * v0_mps, 30.0, what="cruise")
        at = robot.truth()
        t0 = ls.t_s
        sup.estop()
        ls.step(1)
        ls.run_until(lambda: sup.loop.moving_s() is None, MAX_ROLL_S, what="at rest",
                     every_s=0.01)
        end = robot.truth()
        stop = sup.status()["stop"] or {}
        return {
            "floor": floor, "v0_mps": float(at["v_mps"]),
            "distance_m": math.hypot(end["x_m"] - at["x_m"], end["y_m"] - at["y_m"]),
            "time_s": ls.t_s - t0,
            "drift_m": abs(end["y_m"] - at["y_m"]),
            "heading_change_rad": abs(math.remainder(end["theta_rad"] - at["theta_rad"],
                                                     math.tau)),
            "status_distance_m": stop.get("distance_m"),
            "status_category": stop.get("category"),
            "status_outcome": stop.get("outcome"),
        }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--v0", type=float, default=1.0, help="speed at the stop [m/s]")
    p.add_argument("--floors", nargs="+", default=["floor-a", "floor-c"])
    p.add_argument("--json", metavar="FILE", help="write the figures as JSON too")
    args = p.parse_args(argv)
    rows = [measure_rollout(f, args.v0) for f in args.floors]
    print(f"{'floor':<10} {'v0 m/s':>7} {'rolled m':>9} {'time s':>7} {'drift m':>8} "
          f"{'heading rad':>12}")
    for r in rows:
        print(f"{r['floor']:<10} {r['v0_mps']:>7.2f} {r['distance_m']:>9.2f} "
              f"{r['time_s']:>7.1f} {r['drift_m']:>8.2f} {r['heading_change_rad']:>12.3f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
