"""Drive health in the loop (lockstep): bus voltage, temperatures and Iq
polled by RTR at a low rate and shown in status; the torque limit derated
above drives.temperature_derate_c; over-temperature and undervoltage are
faults. Simulated time throughout: the same figures on any machine."""

from __future__ import annotations

import math

import pytest

from firmware_io.bus import can_frame_bits
from slipd import config
from slipd.safety import FaultCode, State

LINE = {"type": "line", "length_m": 20.0}


def running(rig):
    rig.wait_until(rig.ready, 2.0, what="drives heard from")
    rig.sup.start(LINE)
    rig.wait_state(State.RUNNING, 5.0)


def test_polled_at_a_low_rate_and_shown_in_status(make_rig):
    rig = make_rig()
    rig.run_for(1.0)
    h = rig.sup.status()["health"]
    # 6 requests (2 drives x bus, temperature, Iq) per 0.1 s: one every 17 cycles at 1 kHz
    assert h["enabled"] and h["poll_every_cycles"] == 17
    assert 1000 // 17 - 1 <= h["requests"] <= 1000 // 17 + 1
    # one 0-byte RTR (55 bits) and its 8-byte answer (135 bits) per 17 ms
    bits = (can_frame_bits(0) + can_frame_bits(8)) * 1000 / 17
    assert h["bus_load_bits_per_s"] == pytest.approx(bits) == pytest.approx(11176, abs=1)
    assert h["bus_load_bits_per_s"] / 1e6 < 0.012  # 1.1 % of a 1 Mbit/s bus
    for d in h["drives"]:
        assert d["bus_voltage_v"] == pytest.approx(24.0)
        assert d["fet_temperature_c"] == pytest.approx(25.0, abs=0.01)
        assert d["motor_temperature_c"] == pytest.approx(25.0, abs=0.01)
        assert d["iq_measured_a"] == 0.0
        assert all(age is not None and age <= 0.11 for age in d["age_s"].values())
    assert h["torque_derate"] == 1.0
    from slipd.ctl import status_lines

    lines = status_lines(rig.sup.status())
    assert any(ln.startswith("health left") and "bus 24.000 V" in ln and "FET 25.0 C" in ln
               for ln in lines), lines
    # ... and in the flight record (the recordings' /slipd/drives channel):
    # unknown (NaN) until the first answers, then the polled values.
    rec = rig.sup.recorder.snapshot(1.0)
    for key, want in (("bus_voltage_l_v", 24.0), ("bus_voltage_r_v", 24.0),
                      ("drive_temp_l_c", 25.0), ("drive_temp_r_c", 25.0)):
        col = rec[key]
        assert math.isnan(col[0]) and col[-1] == pytest.approx(want, abs=0.01), key


def test_hot_drive_derates_the_torque_limit_then_faults(make_rig):
    rig = make_rig()
    running(rig)
    tau_max = rig.sup.controller.gains.tau_max
    rig.robot.drives[0].set_temperatures(fet_c=90.0)  # halfway from 80 to 100 C
    rig.run_for(0.15)  # the next temperature answer (every 0.1 s)
    h = rig.sup.status()["health"]
    assert h["torque_derate"] == pytest.approx(0.5, abs=0.01)
    assert rig.sup.loop.limiter.tau_max_nm == pytest.approx(tau_max * h["torque_derate"])
    assert rig.sup.state is State.RUNNING
    from slipd.ctl import status_lines

    assert any(ln.startswith("torque derate") for ln in status_lines(rig.sup.status()))
    rig.robot.drives[1].set_temperatures(motor_c=100.5)
    rig.run_for(0.15)
    f = rig.sup.fault
    assert rig.sup.state is State.FAULT and f.code is FaultCode.DRIVE_OVER_TEMPERATURE
    assert "right drive (node 1)" in f.reason and "motor 100.5 C" in f.reason
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)


def test_undervoltage_is_a_fault(make_rig):
    rig = make_rig(sections={"drives": {"undervoltage_fault_v": 20.0}})
    running(rig)
    rig.robot.drives[1].set_bus_voltage(19.0)  # above the drive's own 10.5 V trip
    rig.run_for(0.15)
    f = rig.sup.fault
    assert rig.sup.state is State.FAULT and f.code is FaultCode.DRIVE_UNDERVOLTAGE
    assert "19.00 V" in f.reason and "20 V" in f.reason
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)


def test_off_sends_no_request(make_rig):
    rig = make_rig(sections={"drives": {"health_poll_period_s": 0.0,
                                        "undervoltage_check": False}})
    rig.run_for(0.5)
    h = rig.sup.status()["health"]
    assert not h["enabled"] and h["requests"] == 0 and h["bus_load_bits_per_s"] == 0.0


@pytest.mark.parametrize("protocol", ["odrive", "cia402"])
def test_undervoltage_threshold_is_derived_from_the_drives_voltage(make_rig, protocol):
    """undervoltage_fault_v = 0 (the default): 80 % of the first reading
    (24 V: 19.2 V), so 18 V on a 24 V bus faults while driving, above the
    drives' own trip levels."""
    rig = make_rig(protocol=protocol)
    running(rig)
    h = rig.sup.status()["health"]
    assert h["undervoltage_v"] == pytest.approx(19.2)
    assert h["undervoltage_source"] == "derived: 80% of the first reading, 24.00 V"
    from slipd.ctl import status_lines

    assert any("undervoltage" in x and "19.2" in x for x in status_lines(rig.sup.status()))
    rig.robot.drives[0].set_bus_voltage(18.0)
    rig.run_for(0.15)
    f = rig.sup.fault
    assert rig.sup.state is State.FAULT and f.code is FaultCode.DRIVE_UNDERVOLTAGE, f
    assert "18.00 V" in f.reason and \
        "the derived threshold (80% of the first reading, 24.00 V) = 19.2 V" in f.reason
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)


def test_no_undervoltage_check_without_bus_voltage_unless_configured():
    with pytest.raises(config.ConfigError) as e:
        config.from_dict({"drives": {"health_poll_period_s": 0.0}})
    assert e.value.key == "drives.undervoltage_check" and "\n" not in str(e.value)
    config.from_dict({"drives": {"health_poll_period_s": 0.0, "undervoltage_check": False}})


def test_derate_must_be_below_fault():
    with pytest.raises(config.ConfigError, match="temperature_derate_c.*below"):
        config.from_dict({"drives": {"temperature_derate_c": 100.0,
                                     "temperature_fault_c": 90.0}})


def test_a_drive_that_stops_answering_is_warned_about_once():
    """Node 0 answers, node 1 is absent: after 5 rounds (0.5 s) one warning
    per kind for node 1, none for node 0, none repeated (simulated clock)."""
    import uuid

    import can

    from firmware_io.clock import SimClock
    from firmware_io.odrive.client import ODriveAxis
    from firmware_io.poller import BusPoller
    from hil.odrive import VirtualODrive
    from slipd.health import HealthMonitor

    ch = f"hl-{uuid.uuid4().hex[:10]}"
    clock = SimClock()
    drive_bus, host_bus = (can.Bus(interface="virtual", channel=ch) for _ in range(2))
    try:
        dp, hp = BusPoller(drive_bus), BusPoller(host_bus)
        drive = VirtualODrive(drive_bus, 0, notifier=dp, clock=clock).start(threaded=False)
        axes = [ODriveAxis(host_bus, n, notifier=hp, clock=clock) for n in (0, 1)]
        h = HealthMonitor(config.from_dict({}), axes, 1000.0)
        warnings: list[tuple[float, str]] = []
        for cycle in range(2000):
            clock.advance_ns(1_000_000)
            dp.poll()
            drive.tick(clock())
            hp.poll()
            if h.poll(cycle):
                warnings += [(clock(), w) for w in h.stale(clock())]
                assert h.check() is None
        assert [w for _, w in warnings] == [
            f"right drive (node 1) answered no {k} request (never): its health check is blind"
            for k in ("bus", "temperature", "iq")]
        assert all(0.5 <= t - 1000.0 <= 0.52 for t, _ in warnings)
        drive.stop()
        for a in axes:
            a.close()
    finally:
        drive_bus.shutdown()
        host_bus.shutdown()


# -- CiA 402: the DC link circuit voltage 0x6079 -------------------------------------------
DUAL = {"cia402_nodes": ((1, 0), (1, 1))}  # one dual-channel node: no TPDO to spare


def _sdo_in_the_loop(monkeypatch, rig) -> list[str]:
    """Records an SDO transfer made while the loop runs a cycle (lockstep:
    housekeeping and the loop share the rig's thread, so the thread cannot
    tell them apart; the cycle can)."""
    from firmware_io.cia402.network import PumpedSdoClient

    inside = [False]
    seen: list[str] = []
    loop = rig.sup.loop
    cycle = loop._cycle

    def wrapped(*args, **kwargs):
        inside[0] = True
        try:
            return cycle(*args, **kwargs)
        finally:
            inside[0] = False

    monkeypatch.setattr(loop, "_cycle", wrapped)
    for name in ("upload", "download"):
        orig = getattr(PumpedSdoClient, name)

        def spy(self, index, subindex, *a, _orig=orig, **k):
            if inside[0]:
                seen.append(f"0x{index:04X}:{subindex}")
            return _orig(self, index, subindex, *a, **k)

        monkeypatch.setattr(PumpedSdoClient, name, spy)
    return seen


@pytest.mark.parametrize("layout", ["two nodes", "dual-channel"])
def test_cia402_dc_link_voltage_in_status_metrics_and_record(make_rig, monkeypatch, layout):
    rig = make_rig(protocol="cia402", robot_kwargs=DUAL if layout == "dual-channel" else None)
    in_loop = _sdo_in_the_loop(monkeypatch, rig)
    rig.run_for(1.0)
    h = rig.sup.status()["health"]
    # judged 10 times per drives.health_poll_period_s (0.1 s); nothing asked
    assert h["enabled"] and h["poll_every_cycles"] == 10 and h["requests"] == 0
    if layout == "two nodes":
        sources = ["TPDO 3 (0x381) every 100 SYNCs", "TPDO 3 (0x382) every 100 SYNCs"]
        bits = 2 * can_frame_bits(4) * 10      # 1900 bit/s: 0.19 % of 1 Mbit/s
    else:
        sources = ["SDO every 0.1 s (no free TPDO)"] * 2
        bits = 2 * can_frame_bits(8) * 10      # one node, request and answer: 2700 bit/s
    assert [d["source"] for d in h["drives"]] == sources
    assert h["bus_load_bits_per_s"] == pytest.approx(bits)
    for d in h["drives"]:
        assert d["bus_voltage_v"] == pytest.approx(24.0) and d["age_s"]["bus"] <= 0.11
        assert d["fet_temperature_c"] is None and d["error"] is None
    assert in_loop == []  # never an SDO transfer inside a control cycle
    from slipd.ctl import status_lines

    lines = status_lines(rig.sup.status())
    assert any(ln.startswith("health left") and "bus 24.000 V" in ln and sources[0] in ln
               for ln in lines), lines
    rec = rig.sup.recorder.snapshot(1.0)
    assert rec["bus_voltage_l_v"][-1] == pytest.approx(24.0)
    assert rec["bus_voltage_r_v"][-1] == pytest.approx(24.0)
    pytest.importorskip("prometheus_client")
    from slipd.telemetry.metrics_server import _status_metrics

    fams = {f.name: f for f in _status_metrics(rig.sup.status(), rig.sup)}
    volts = {s.labels["drive"]: s.value for s in fams["slipd_drive_bus_voltage_volts"].samples}
    assert volts == {"left": pytest.approx(24.0), "right": pytest.approx(24.0)}


@pytest.mark.parametrize(("layout", "latest_s"), [("two nodes", 0.111),
                                                  ("dual-channel", 0.161)])
def test_cia402_undervoltage_is_a_fault_with_torque_off(make_rig, monkeypatch, layout,
                                                       latest_s):
    """The right node's DC link sags to 19 V, above the drive's own 10.5 V
    trip, under drives.undervoltage_fault_v = 20 V: fault 29 within one
    reporting period (the TPDO every 0.1 s, judged every 10 ms; over SDO the
    housekeeping's 50 ms on top), torque off, no SDO in the loop."""
    rig = make_rig(protocol="cia402", sections={"drives": {"undervoltage_fault_v": 20.0}},
                   robot_kwargs=DUAL if layout == "dual-channel" else None)
    in_loop = _sdo_in_the_loop(monkeypatch, rig)
    running(rig)
    rig.run_for(0.3)
    rig.robot.drives[1].set_bus_voltage(19.0)
    t0 = rig.clock()
    rig.wait_state(State.FAULT, 0.3)
    f = rig.sup.fault
    late = f.t_s - t0
    print(f"{layout}: undervoltage fault {late * 1e3:.0f} ms after the sag: {f.reason}")
    assert f.code is FaultCode.DRIVE_UNDERVOLTAGE and late <= latest_s
    # (a dual-channel node's one DC link is both wheels': the left one names it first)
    who = "right drive (CiA 402 node 2)" if layout == "two nodes" else \
        "left drive (CiA 402 node 1)"
    assert who in f.reason and "DC link at 19.00 V (0x6079)" in f.reason
    assert "drives.undervoltage_fault_v = 20 V" in f.reason
    rig.run_for(0.5)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
    assert in_loop == []


def test_cia402_absurd_dc_link_reading_is_said_once_and_changes_nothing(make_rig):
    rig = make_rig(protocol="cia402", sections={"drives": {"undervoltage_fault_v": 20.0}})
    running(rig)
    rig.robot.drives[0].set_bus_voltage(5000.0)  # 5 000 000 mV: no DC link's
    rig.run_for(0.5)
    assert rig.sup.state is State.RUNNING and rig.sup.fault is None
    h = rig.sup.status()["health"]["drives"][0]
    assert h["bus_voltage_v"] == pytest.approx(24.0) and h["rejected"] == 5
    said = [w["message"] for w in rig.sup.status()["warnings"] if "0x6079" in w["message"]]
    assert said == ["left drive (CiA 402 node 1): DC link circuit voltage 0x6079 read 5000000 "
                    "mV, over 1000 V: not a voltage, ignored until it reads one again"]
    # ... the check is blind while it lasts: said once more after 5 periods
    rig.run_for(0.5)
    said = [w["message"] for w in rig.sup.status()["warnings"] if "0x6079" in w["message"]]
    assert len(said) == 2 and "sent no DC link voltage 0x6079" in said[1], said
    # a voltage again: taken, and a new absurd one is said again
    rig.robot.drives[0].set_bus_voltage(23.5)
    rig.run_for(0.2)
    assert rig.sup.status()["health"]["drives"][0]["bus_voltage_v"] == pytest.approx(23.5)
    rig.robot.drives[0].set_bus_voltage(5000.0)
    rig.run_for(0.2)
    said = [w["message"] for w in rig.sup.status()["warnings"] if "0x6079" in w["message"]]
    assert len(said) == 3 and said[2] == said[0]
    assert rig.sup.state is State.RUNNING


def test_cia402_drive_trips_by_itself_below_its_own_level(make_rig):
    # the check off: the drive's own trip
    rig = make_rig(protocol="cia402", sections={"drives": {"undervoltage_check": False}})
    running(rig)
    rig.robot.drives[0].set_bus_voltage(9.0)
    rig.wait_state(State.FAULT, 0.05)
    f = rig.sup.fault
    assert f.code is FaultCode.DRIVE_ERROR and "EMCY 0x3220" in f.reason, f
    rig.run_for(0.5)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)


def test_cia402_an_eds_without_0x6079_cannot_check_undervoltage(make_rig, tmp_path):
    from firmware_io.cia402.od import SHIPPED_EDS
    from slipd.supervisor import CommandError

    text = SHIPPED_EDS[1].read_text()
    start = text.index("[6079]")
    eds = tmp_path / "maker.eds"
    eds.write_text(text[:start] + text[text.index("[", start + 1):])
    rig = make_rig(protocol="cia402", sections={"drives": {
        "undervoltage_fault_v": 20.0, "left_eds_file": str(eds)}})
    rig.run_for(0.2)
    with pytest.raises(CommandError, match=r"cannot arm: left drive: node 1: EDS maker.eds has "
                                           r"no 0x6079 DC link circuit voltage; drives."
                                           r"undervoltage_fault_v cannot be checked: set it "
                                           r"to 0"):
        rig.sup.start(LINE)
    assert all(d.torque_command() == 0.0 for d in rig.robot.drives)
