"""`slipd drives`: find the drives, check their configuration over SDO, fix it.

The survey tests run in lockstep: two VirtualODrives and the host on one
simulated clock, 1 ms per pump, nothing threaded, so every count and every
simulated duration below is the same on an idle or a loaded machine. The
CLI tests go through `slipd.cli.main` on python-can's in-process virtual bus
(threaded drives, generous timeouts: they assert behaviour, not timing).
"""

from __future__ import annotations

import uuid

import can
import pytest

from firmware_io.clock import SimClock
from firmware_io.odrive.codec import ControlMode
from firmware_io.odrive.endpoints import EndpointTable
from firmware_io.poller import BusPoller
from hil.odrive import VirtualODrive
from slipd import config
from slipd import drive_checks as dc
from slipd.cli import main
from slipd.control.server import ControlServer
from slipd.drives import render, survey
from slipd.safety import State
from slipd.supervisor import CommandError

TABLE = EndpointTable.shipped()
# What the daemon's configuration says about the drives (every check armed).
SECTIONS = {
    "can": {"interface": "virtual", "bitrate": 1_000_000},
    "drives": {"torque_constant_nm_a": 0.04},
}
GOOD = {"watchdog_enabled": True, "watchdog_timeout_s": 0.1, "control_mode": ControlMode.TORQUE,
        "torque_constant_nm_a": 0.04, "velocity_limit_rev_s": 100.0, "current_limit_a": 30.0,
        "encoder_period_s": 0.001, "heartbeat_period_s": 0.1}
# The drive the issue asks for: watchdog off, wrong torque constant, velocity mode.
BAD = {**GOOD, "watchdog_enabled": False, "watchdog_timeout_s": 0.0,
       "torque_constant_nm_a": 0.05, "control_mode": ControlMode.VELOCITY}


def make_cfg(channel: str, **sections) -> config.Config:
    doc = {k: dict(v) for k, v in SECTIONS.items()}
    doc["can"]["channel"] = channel
    for name, values in sections.items():
        doc.setdefault(name, {}).update(values)
    return config.from_dict(doc)


class World:
    """Virtual drives on one SimClock: step() = 1 ms, their frames handled."""

    def __init__(self, channel: str, drives: dict[int, dict]) -> None:
        self.clock = SimClock()
        self.buses: list[can.BusABC] = []
        self.drives: dict[int, VirtualODrive] = {}
        self.pollers: list[BusPoller] = []
        for node, kw in drives.items():
            bus = can.Bus(interface="virtual", channel=channel)
            poller = BusPoller(bus)
            self.buses.append(bus)
            self.pollers.append(poller)
            self.drives[node] = VirtualODrive(bus, node, notifier=poller, clock=self.clock,
                                              **kw).start(threaded=False)
        self.host = can.Bus(interface="virtual", channel=channel)
        self.host_frames = 0

    def step(self) -> None:
        self.clock.advance_ns(1_000_000)
        for poller in self.pollers:
            poller.poll()
        for d in self.drives.values():
            d.tick(self.clock())

    def close(self) -> None:
        for d in self.drives.values():
            d.stop()
        for bus in [*self.buses, self.host]:
            bus.shutdown()


@pytest.fixture
def world():
    made: list[World] = []

    def make(drives: dict[int, dict]) -> tuple[World, str]:
        channel = f"drv-{uuid.uuid4().hex[:10]}"
        w = World(channel, drives)
        made.append(w)
        return w, channel

    yield make
    for w in made:
        w.close()


def run_survey(w: World, channel: str, apply: bool = False, **sections):
    return survey(w.host, make_cfg(channel, **sections), TABLE, clock=w.clock,
                  world_step=w.step, nodes=(0, 1), apply=apply)


def wrong(report) -> set[str]:
    return {f.path for f in report.findings if not f.ok}


def test_finds_and_fixes_a_misconfigured_drive(world):
    w, ch = world({0: BAD, 1: GOOD})
    t0 = w.clock()
    before = run_survey(w, ch)
    took_s = w.clock() - t0
    assert [r.node_id for r in before] == [0, 1] and all(r.heard for r in before)
    assert before[0].firmware == "0.6.10" and before[0].state == "IDLE"
    assert wrong(before[0]) == {dc.WATCHDOG_ENABLE, dc.WATCHDOG_TIMEOUT, dc.TORQUE_CONSTANT,
                                dc.CONTROL_MODE}
    assert wrong(before[1]) == set() and before[1].ok
    # 0.3 s of listening plus 10 reads and Get_Version per drive, 1 ms each
    assert took_s == pytest.approx(0.3 + 2 * 11 * 0.001, abs=1e-6)
    text = render(before, TABLE)
    assert "WRONG  axis0.config.enable_watchdog" in text and "--apply sets True" in text
    assert w.drives[0].state().sdo_writes == 0  # reading writes nothing

    after = run_survey(w, ch, apply=True)
    assert all(r.ok for r in after), render(after, TABLE)
    assert set(after[0].applied) == wrong(before[0]) and after[0].saved
    assert after[1].applied == [] and not after[1].saved
    d = w.drives[0]
    assert d.state().saves == 1 and d.state().sdo_writes == 4
    d.reboot()  # what the drive boots with
    assert d.param(dc.WATCHDOG_ENABLE) is True
    assert d.param(dc.WATCHDOG_TIMEOUT) == pytest.approx(0.1)
    assert d.param(dc.TORQUE_CONSTANT) == pytest.approx(0.04)
    assert d.param(dc.CONTROL_MODE) == ControlMode.TORQUE
    assert w.drives[1].state().saves == 0  # the good drive was left alone
    assert "fixed  axis0.config.enable_watchdog" in render(after, TABLE)


def test_every_check_says_why(world):
    w, ch = world({0: {**GOOD, "velocity_limit_rev_s": 2.0, "current_limit_a": 10.0,
                       "encoder_period_s": 0.01, "heartbeat_period_s": 0.5,
                       "can_bitrate": 500_000, "input_mode": 2}})
    (r,) = run_survey(w, ch, drives={"left_node_id": 0, "right_node_id": 5})[:1]
    assert wrong(r) == {dc.VEL_LIMIT, dc.CURRENT_LIMIT, dc.ENCODER_RATE, dc.HEARTBEAT_RATE,
                        dc.CAN_BITRATE, dc.INPUT_MODE}
    by = {f.path: f for f in r.findings}
    assert by[dc.VEL_LIMIT].fix == pytest.approx(86.3, abs=0.1)  # 1.2 x 71.9 rev/s at v_max
    assert by[dc.CURRENT_LIMIT].fix is None and "25" in by[dc.CURRENT_LIMIT].want
    assert by[dc.CAN_BITRATE].fix is None and "odrivetool" in by[dc.CAN_BITRATE].why
    assert by[dc.ENCODER_RATE].fix == 1 and by[dc.HEARTBEAT_RATE].fix == 100
    assert all(f.why for f in r.findings)


def test_silent_configured_node_and_another_firmware(world):
    w, ch = world({0: {**GOOD, "firmware_version": (0, 6, 11)}})
    reports = run_survey(w, ch, apply=True)
    assert [r.node_id for r in reports] == [0, 1]
    assert "firmware 0.6.11" in reports[0].problem and "0.6.10" in reports[0].problem
    assert reports[0].findings == [] and w.drives[0].state().sdo_reads == 0
    assert not reports[1].heard and "no answer to Get_Version" in reports[1].problem
    assert w.drives[0].state().sdo_writes == 0 and w.drives[0].state().saves == 0
    text = render(reports, TABLE)
    assert "PROBLEM" in text and "not heard" in text


def test_sdo_errors_leave_the_drive_unchanged(world):
    w, ch = world({0: BAD})
    w.drives[0].set_sdo_fault("bad_value")
    (r, _) = run_survey(w, ch, apply=True)
    assert "enable_watchdog" in r.problem and r.applied == []
    assert w.drives[0].state().sdo_writes == 0 and w.drives[0].state().saves == 0


def test_apply_refuses_an_armed_drive(world):
    w, ch = world({0: {**BAD, "watchdog_enabled": True, "watchdog_timeout_s": 1.0}})
    from firmware_io.odrive.codec import AxisState, SetAxisState

    arb, data = SetAxisState(0, AxisState.CLOSED_LOOP_CONTROL).encode()
    w.host.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    w.step()
    (r, _) = run_survey(w, ch, apply=True)
    assert "CLOSED_LOOP_CONTROL" in r.problem and "IDLE" in r.problem
    assert w.drives[0].state().sdo_writes == 0


def write_toml(path, channel: str) -> None:
    path.write_text(
        f'[can]\ninterface = "virtual"\nchannel = "{channel}"\nbitrate = 1000000\n'
        '[drives]\ntorque_constant_nm_a = 0.04\n'
        '[loop]\nrealtime_priority = 0\nlock_memory = false\n'
        f'[state]\ndirectory = "{path.parent / "state"}"\n'
        f'[socket]\npath = "{path.parent / "none.sock"}"\n')


def test_cli_apply_on_the_virtual_bus(tmp_path, capsys):
    channel = f"drv-{uuid.uuid4().hex[:10]}"
    cfg = tmp_path / "slipd.toml"
    write_toml(cfg, channel)
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(2)]
    drives = [VirtualODrive(buses[0], 0, **BAD).start(),
              VirtualODrive(buses[1], 1, **GOOD).start()]
    try:
        args = ["drives", "--config", str(cfg), "--timeout-s", "2", "--listen-s", "0.3"]
        assert main(args) == 1
        assert "WRONG" in capsys.readouterr().out
        assert main([*args, "--apply"]) == 0, capsys.readouterr().out
        out = capsys.readouterr().out
        assert "fixed" in out and "saved" in out
        assert drives[0].state().saves == 1 and drives[0].param(dc.WATCHDOG_ENABLE) is True
    finally:
        for d in drives:
            d.stop()
        for b in buses:
            b.shutdown()


def test_cli_apply_refused_while_the_daemon_answers(tmp_path, capsys):
    channel = f"drv-{uuid.uuid4().hex[:10]}"
    cfg = tmp_path / "slipd.toml"
    write_toml(cfg, channel)
    sock = tmp_path / "daemon.sock"
    bus = can.Bus(interface="virtual", channel=channel)
    drive = VirtualODrive(bus, 0, **BAD).start()
    server = ControlServer(sock, lambda req: {"state": "idle"}).start()
    try:
        assert main(["drives", "--config", str(cfg), "--apply", "--socket", str(sock)]) == 2
        err = capsys.readouterr().err
        assert "daemon answers" in err and "nothing was written" in err
        assert len(err.strip().splitlines()) == 1
        assert drive.state().rx_frames == 0  # not a frame reached the drive
    finally:
        server.stop()
        drive.stop()
        bus.shutdown()


def test_cli_bad_input_is_one_line(tmp_path, capsys):
    cfg = tmp_path / "slipd.toml"
    write_toml(cfg, "unused")
    assert main(["drives", "--config", str(cfg), "--endpoints", str(tmp_path / "no.json")]) == 2
    assert "cannot read endpoint table" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["drives", "--config", str(cfg), "--node", "99"])
    assert "0..62" in capsys.readouterr().err


def test_the_daemon_refuses_to_arm_a_drive_without_a_watchdog(make_rig):
    rig = make_rig(robot_kwargs={"watchdog_timeout_s": 0.0})  # the drives' watchdog off
    rig.wait_until(rig.ready, 2.0, what="drives heard from")
    with pytest.raises(CommandError, match=r"cannot arm: node 0: axis0.config.enable_watchdog"
                       r" = False \(want True\).*slipd drives --apply"):
        rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.sup.state is State.IDLE
    # fixed on the drive (as slipd drives --apply would): the next start arms
    for d in rig.robot.drives:
        d.set_param(dc.WATCHDOG_TIMEOUT, 0.1)
        d.set_param(dc.WATCHDOG_ENABLE, True)
    rig.run_for(0.01)  # the answers to the reads the refusal sent again
    rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None


def test_readiness_waits_for_the_arm_checks_answers(make_rig):
    """Drives heard from is not enough to arm: the arm check's answers must
    be in too. Before the robot has answered anything, and while one drive
    leaves the watchdog read unanswered, status names what is awaited, the
    rig is not ready and a start is refused with that line; once answered,
    the same start arms. (A start sent as soon as heartbeats flowed failed
    this way on a loaded machine.)"""
    rig = make_rig()
    pending = rig.sup.status()["arm_check_pending"]
    assert pending.startswith("node 0 has not answered Get_Version"), pending
    rig.robot.drives[1].set_sdo_fault("silent")  # before the robot reads the requests
    rig.run_for(0.5)
    assert not rig.ready()
    pending = rig.sup.status()["arm_check_pending"]
    assert pending == ("node 1 has not answered the read of axis0.config.enable_watchdog "
                       f"(endpoint {TABLE['axis0.config.enable_watchdog'].id}); try again")
    with pytest.raises(CommandError, match="cannot arm: node 1 has not answered the read"):
        rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.sup.state is State.IDLE
    rig.robot.drives[1].set_sdo_fault(None)  # the refusal asked again
    rig.wait_until(rig.ready, 0.1, what="arm check answered")
    assert rig.sup.status()["arm_check_pending"] is None
    rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE and rig.sup.fault is None


def test_the_daemon_warns_about_a_watchdog_longer_than_configured(make_rig):
    # config: 0.1 s; drives as out of the box (position control)
    rig = make_rig(robot_kwargs={"watchdog_timeout_s": 0.3, "control_mode": ControlMode.POSITION})
    rig.wait_until(rig.ready, 2.0, what="drives heard from")
    rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE
    warnings = [w["message"] for w in rig.sup.status()["warnings"]]
    assert any("watchdog_timeout = 0.3 (want 0.005..0.1 s)" in w for w in warnings), warnings
    # every check slipd drives makes, as warnings, each once: these drives
    # boot in position control (the firmware default)
    mode = [w for w in warnings if "control_mode = 3" in w]
    assert len(mode) == 2 and {w.split(":")[0] for w in mode} == {"node 0", "node 1"}
    rig.sup.start({"type": "line", "length_m": 0.3})
    assert rig.wait_state(State.IDLE, 10.0) is State.IDLE
    assert [w["message"] for w in rig.sup.status()["warnings"]] == warnings


@pytest.mark.parametrize("change,words", [
    ({"firmware_version": (0, 6, 11)}, "firmware 0.6.11"),
    ({"hardware_version": (4, 4, 58)}, "hardware 4.4.58"),
    ({"silent": True}, "has not answered Get_Version"),
    ({"sdo": "silent"}, "has not answered the read of axis0.config.enable_watchdog"),
    ({"sdo": "bad_value"}, "answer"),
])
def test_arm_check_reasons(world, change, words):
    from firmware_io.odrive.client import ODriveAxis
    from slipd.arm_check import ArmCheck

    kw = {**GOOD, **{k: v for k, v in change.items() if k.endswith("_version")}}
    w, ch = world({0: kw})
    if change.get("silent"):
        w.drives[0].set_silent(True)
    if "sdo" in change:
        w.drives[0].set_sdo_fault(change["sdo"])
    poller = BusPoller(w.host)
    axis = ODriveAxis(w.host, 0, notifier=poller, clock=w.clock)
    check = ArmCheck(make_cfg(ch), TABLE)
    check.request(axis)
    for _ in range(5):
        w.step()
        poller.poll()
    why, warnings = check.problem(axis)
    assert why is not None and words in why and "\n" not in why
    axis.close()


def test_cli_a_refused_frame_is_one_line(tmp_path, capsys, monkeypatch):
    """The interface refuses every frame (bus off): one line, exit 2."""
    channel = f"drv-{uuid.uuid4().hex[:10]}"
    cfg = tmp_path / "slipd.toml"
    write_toml(cfg, channel)

    def refuse(self, msg, timeout=None):
        raise can.CanOperationError("Transmit buffer full (bus off?)")

    monkeypatch.setattr(can.interfaces.virtual.VirtualBus, "send", refuse)
    assert main(["drives", "--config", str(cfg), "--listen-s", "0.05"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("slipd drives: CAN: ") and "bus off" in err
    assert len(err.strip().splitlines()) == 1
