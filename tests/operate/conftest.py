"""A daemon as `slipd run` builds it (supervisor + control socket) on an
in-process virtual robot, for slipctl end-to-end tests."""

import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from polling import wait_until
from supervisor.conftest import REALTIME_ROBOT, realtime_doc

from firmware_io.virtual.robot import VirtualRobot
from slipd import config
from slipd.control.handler import CommandHandler
from slipd.control.server import ControlServer
from slipd.supervisor import CommandError, Supervisor


class Daemon:
    def __init__(self, robot, sup, server, socket_path: Path) -> None:
        self.robot, self.sup, self.server, self.socket = robot, sup, server, socket_path

    def drives_ready(self) -> bool:
        loop = self.sup.loop
        return all(r.hb_age_s < 0.3 and r.enc_age_s < 0.05 for r in (loop.left, loop.right)) \
            and loop.telemetry.imu_age_s < 0.1


@pytest.fixture
def daemon(tmp_path) -> Iterator[Daemon]:
    channel = f"op-{uuid.uuid4().hex[:12]}"
    robot = VirtualRobot(floor="floor-a", can_interface="virtual", can_channel=channel, seed=5,
                         **REALTIME_ROBOT)
    robot.start()
    doc = realtime_doc(channel, robot.imu_path, str(tmp_path / "state"))
    doc["telemetry"] = {"recorder_s": 5.0}
    cfg = config.from_dict(doc)
    sup = Supervisor(cfg).open()
    robot.on_position_fix = lambda t, x, y: sup.position_fix(x, y, t)
    path = tmp_path / "slipd.sock"
    server = ControlServer(path, CommandHandler(sup, (CommandError,))).start()
    d = Daemon(robot, sup, server, path)
    wait_until(d.drives_ready, 5.0, what="drives heard from")
    try:
        yield d
    finally:
        server.stop()
        sup.close()
        robot.stop()
