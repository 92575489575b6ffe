"""The daemon's memory over a short soak, in a process of its own (so that
nothing else the test run allocated counts): a lockstep rig with the default
configuration but a 5 s flight recorder; rounds of the longest plan
limits.plan_max_mb admits (a 240 m line), driven briefly, a drive silenced
(fault, category 0: a fault dump), reset. Prints the resident set [bytes]
as JSON: idle, after each plan, after each round."""

from __future__ import annotations

import json
import sys
import tempfile

from hil.lockstep import lockstep_rig
from slipd.memory import rss_bytes
from slipd.safety import State
from slipd.supervisor import CommandError


def main(rounds: int) -> None:
    out: dict[str, object] = {"planned": [], "rounds": []}
    with lockstep_rig("floor-a", seed=3, state_dir=tempfile.mkdtemp(prefix="slipd-soak-"),
                      sections={"telemetry": {"recorder_s": 5.0}}) as ls:
        sup = ls.sup
        ls.wait_ready()
        ls.run_for(5.2)  # the recorder's ring is full (every page touched)
        try:
            sup.start({"type": "line", "length_m": 290.0})
        except CommandError as exc:
            out["refused"] = str(exc)
        for i in range(rounds + 1):
            sup.start({"type": "line", "length_m": 240.0})
            out["planned"].append(rss_bytes())  # type: ignore[union-attr]
            ls.run_for(0.3)
            ls.robot.silence_drive(0, True)
            ls.run_until(lambda: sup.state is State.FAULT, 5.0, what="fault")
            ls.robot.silence_drive(0, False)
            ls.run_for(1.0)
            sup.flush_recordings()
            for _ in range(50):  # reset once the robot is at rest and the drive heard
                try:
                    sup.reset()
                    break
                except CommandError:
                    ls.run_for(0.2)
            ls.run_until(lambda: sup.state is State.IDLE, 5.0, what="idle")
            if i == 0:
                out["idle"] = rss_bytes()  # after one of everything
            else:
                out["rounds"].append(rss_bytes())  # type: ignore[union-attr]
        out["fault_dumps"] = sup.status()["recording"]["fault_dumps"]
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4)
