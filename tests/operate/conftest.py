"""A daemon as `slipd run` builds it (supervisor + control socket) on an
in-process virtual robot in free-running lockstep, for slipctl end-to-end
tests."""

from collections.abc import Iterator
from pathlib import Path

import pytest
from polling import wait_until

from hil.lockstep import heard_from, lockstep_rig
from slipd.control.handler import CommandHandler
from slipd.control.server import ControlServer
from slipd.supervisor import CommandError


class Daemon:
    def __init__(self, robot, sup, server, socket_path: Path) -> None:
        self.robot, self.sup, self.server, self.socket = robot, sup, server, socket_path

    def drives_ready(self) -> bool:
        return heard_from(self.sup)


@pytest.fixture
def daemon(tmp_path) -> Iterator[Daemon]:
    """The daemon on a lockstep rig stepped by a thread of its own at real
    time: slipctl (another process) and the socket wait on the wall clock,
    while the daemon and the robot share one simulated clock, so a loaded
    machine slows the run and never makes a frame late."""
    with lockstep_rig("floor-a", seed=5, sections={"telemetry": {"recorder_s": 5.0}},
                      state_dir=str(tmp_path / "state")) as ls:
        sup = ls.sup
        path = tmp_path / "slipd.sock"
        server = ControlServer(path, CommandHandler(sup, (CommandError,))).start()
        d = Daemon(ls.robot, sup, server, path)
        ls.start_background(speed=1.0)
        try:
            wait_until(d.drives_ready, 5.0, what="drives heard from")
            yield d
        finally:
            server.stop()
            ls.stop_background()
