"""WitImuClient against VirtualWitImu through a real pseudo-terminal."""

from __future__ import annotations

import math
import os
import threading
import time

import pytest
import serial

from firmware_io.imu import wit
from firmware_io.imu.base import Imu, ImuOpenError
from firmware_io.imu.client import WitImuClient
from firmware_io.imu.wit import TYPE_QUATERNION, WitParser
from hil.imu import VirtualWitImu

ANGLE_LSB = math.radians(180.0 / 32768)
RATE_LSB = math.radians(2000.0 / 32768)


@pytest.fixture
def imu():
    made = []

    def make(rate_hz=200.0, **kw):
        dev = VirtualWitImu(rate_hz, **kw)
        made.append(dev)
        return dev.start()

    yield make
    for dev in made:
        dev.stop()


@pytest.fixture(params=["thread", "polled"])
def client(request):
    """Clients in both modes: a reader thread, or polled (here by a stand-in
    for the control loop calling poll() every millisecond)."""
    made = []
    stop = threading.Event()
    pollers = []

    def make(path, **kw):
        kw.setdefault("reconnect_interval_s", 0.02)
        kw.setdefault("polled", request.param == "polled")
        c = WitImuClient(path, 115200, **kw)
        made.append(c)
        if c.polled:
            def loop() -> None:
                while not stop.wait(0.001):
                    c.poll()
            t = threading.Thread(target=loop, daemon=True)
            t.start()
            pollers.append(t)
        return c

    yield make
    stop.set()
    for t in pollers:
        t.join(1.0)
    for c in made:
        c.close()


def test_reads_yaw_rate_accel(imu, client, wait_until):
    dev = imu(types=(0x51, 0x52, 0x53, TYPE_QUATERNION))
    dev.set_state(1.0, 0.5, roll_rad=0.1, pitch_rad=-0.2, accel_m_s2=(0.5, -0.25, 9.81))
    c = client(dev.link_path).open()
    assert isinstance(c, Imu) and c.connected
    t0 = time.monotonic()
    for kind in ("angle", "gyro", "accel", "quaternion"):
        assert c.wait_for(kind, 1.0, newer_than=t0), kind
    s = c.snapshot()
    assert s.connected and s.device_path == os.path.realpath(dev.link_path) == dev.path
    assert s.device_path.startswith("/dev/pts/")
    assert s.yaw_rad == pytest.approx(1.0, abs=ANGLE_LSB)
    assert s.roll_rad == pytest.approx(0.1, abs=ANGLE_LSB)
    assert s.pitch_rad == pytest.approx(-0.2, abs=ANGLE_LSB)
    assert s.yaw_rate_rad_s == pytest.approx(0.5, abs=RATE_LSB)
    assert s.accel_m_s2 == pytest.approx((0.5, -0.25, 9.81), abs=0.005)
    assert s.temperature_c == pytest.approx(25.0)
    assert s.quaternion == pytest.approx((math.cos(0.5), 0, 0, math.sin(0.5)), abs=1e-4)
    assert s.age("angle") < 0.05 and s.bad_checksums == 0
    assert not c.is_stale("gyro", 0.05)
    with pytest.raises(ValueError):
        s.age("magnetometer")


def test_source_callback_and_rate(imu, client):
    t_start = time.monotonic()
    dev = imu(rate_hz=100.0, source=lambda: (0.2 * (time.monotonic() - t_start), 0.2))
    c = client(dev.link_path).open()
    assert c.wait_for("angle", 1.0)
    n0, y0 = c.snapshot().packets, c.snapshot().yaw_rad
    time.sleep(0.5)
    s = c.snapshot()
    assert 0.8 * 150 <= s.packets - n0 <= 1.1 * 150  # 3 packets per period at 100 Hz
    assert s.yaw_rad - y0 == pytest.approx(0.1, abs=0.03)
    assert s.yaw_rate_rad_s == pytest.approx(0.2, abs=RATE_LSB)


def test_paused_device_is_stale_not_disconnected(imu, client, wait_until):
    dev = imu()
    c = client(dev.link_path).open()
    assert c.wait_for("gyro", 1.0)
    dev.pause()
    time.sleep(0.1)
    assert c.is_stale("gyro", 0.05) and c.connected and c.snapshot().disconnects == 0
    dev.resume()
    wait_until(lambda: not c.is_stale("gyro", 0.02))


def test_garbage_and_bad_checksums_counted(imu, client, wait_until):
    dev = imu(rate_hz=100.0)
    dev.set_state(1.0, 0.5)  # payload bytes contain no 0x55: counts are exact
    c = client(dev.link_path).open()
    assert c.wait_for("angle", 1.0)
    base = c.snapshot()
    dev.inject_garbage(37)
    wait_until(lambda: c.snapshot().dropped_bytes >= base.dropped_bytes + 37)
    dev.corrupt_next(3)
    wait_until(lambda: c.snapshot().bad_checksums >= base.bad_checksums + 3)
    t = time.monotonic()
    assert c.wait_for("angle", 1.0, newer_than=t)  # still decoding afterwards
    s = c.snapshot()
    assert s.bad_checksums - base.bad_checksums == 3 == dev.counters().bad_checksums_sent
    # garbage bytes + per bad packet (its 11 bytes are all dropped: no 0x55 inside)
    assert s.dropped_bytes - base.dropped_bytes == 37 + 3 * 11
    assert dev.counters().garbage_bytes_sent == 37


def test_unplug_replug_follows_link(imu, client, wait_until):
    events: list[tuple[str, str]] = []
    lock = threading.Lock()

    def record(kind):
        def cb(arg):
            with lock:
                events.append((kind, arg))

        return cb

    dev = imu()
    c = client(dev.link_path, on_disconnect=record("down"), on_connect=record("up")).open()
    assert c.wait_for("angle", 1.0)
    first_path = dev.path
    dev.unplug()
    wait_until(lambda: not c.connected, timeout=1.0)
    s = c.snapshot()
    assert s.disconnects == 1 and s.reconnects == 0
    time.sleep(0.1)  # retries fail while unplugged: link is gone
    assert not c.connected and "does not exist" in c.snapshot().last_error
    assert c.is_stale("angle", 0.05)
    new_path = dev.replug()
    t = time.monotonic()
    assert c.wait_for("angle", 2.0, newer_than=t)
    s = c.snapshot()
    assert s.connected and s.reconnects == 1 and s.device_path == new_path
    with lock:
        assert [e[0] for e in events] == ["down", "up"]
        assert events[1][1] == new_path
    assert first_path.startswith("/dev/pts/")
    # and once more
    dev.unplug()
    wait_until(lambda: not c.connected)
    dev.replug()
    wait_until(lambda: c.snapshot().reconnects == 2 and c.connected)


def test_no_reconnect_mode_stops(imu, client, wait_until):
    dev = imu()
    c = client(dev.link_path, reconnect=False).open()
    assert c.wait_for("angle", 1.0)
    dev.unplug()
    wait_until(lambda: not c.connected)
    dev.replug()
    time.sleep(0.1)
    assert not c.connected and c.snapshot().reconnects == 0


def test_missing_port_one_line_error(client, tmp_path):
    path = str(tmp_path / "ttyUSB9")
    with pytest.raises(ImuOpenError) as info:
        client(path).open()
    msg = str(info.value)
    assert "\n" not in msg and path in msg and "does not exist" in msg


def test_not_a_serial_port_one_line_error(client, tmp_path):
    path = tmp_path / "not-a-tty"
    path.write_bytes(b"")
    with pytest.raises(ImuOpenError) as info:
        client(str(path)).open()
    assert "\n" not in str(info.value) and "cannot open IMU serial port" in str(info.value)


def test_dangling_link_is_missing(client, tmp_path):
    link = tmp_path / "imu0"
    os.symlink("/dev/pts/999999", link)
    with pytest.raises(ImuOpenError, match="does not exist"):
        client(str(link)).open()


def test_wait_for_device_that_appears_later(client, tmp_path, wait_until):
    link = str(tmp_path / "imu0")
    c = client(link).open(require_present=False)
    assert not c.connected
    dev = VirtualWitImu(200.0, link_path=link).start()
    try:
        assert c.wait_for("angle", 2.0)
        s = c.snapshot()
        assert s.connected and s.reconnects == 0 and s.disconnects == 0
    finally:
        c.close()
        dev.stop()
    assert not os.path.lexists(link)


def test_open_waits_for_a_port_that_appears(client, tmp_path):
    link = str(tmp_path / "imu0")
    devs = []
    t = threading.Timer(0.4, lambda: devs.append(VirtualWitImu(200.0, link_path=link).start()))
    t.start()
    t0 = time.monotonic()
    try:
        c = client(link).open(wait_s=5.0)
        waited = time.monotonic() - t0
        assert 0.3 < waited < 3.0 and c.connected
        assert c.wait_for("angle", 2.0)
        c.close()
    finally:
        t.join()
        for d in devs:
            d.stop()


def test_open_wait_times_out_with_one_line_error(client, tmp_path):
    path = str(tmp_path / "ttyUSB9")
    t0 = time.monotonic()
    with pytest.raises(ImuOpenError) as info:
        client(path).open(wait_s=0.3)
    assert time.monotonic() - t0 >= 0.3
    msg = str(info.value)
    assert "\n" not in msg and path in msg and "does not exist" in msg and "waited 0.3 s" in msg


def test_pty_is_a_plain_serial_port(imu):
    dev = imu(rate_hz=100.0)
    with serial.Serial(dev.path, 921600, timeout=0.5) as port:
        data = port.read(66)
    p = WitParser()
    out = p.feed(data)
    assert len(out) >= 4 and p.bad_checksums == 0
    assert {type(x) for x in out} <= {wit.WitAccel, wit.WitGyro, wit.WitAngle}


def test_virtual_imu_validation_and_cleanup(tmp_path):
    with pytest.raises(ValueError):
        VirtualWitImu(0.0)
    with pytest.raises(ValueError):
        VirtualWitImu(10.0, types=(0x54,))
    dev = VirtualWitImu(10.0)
    link = dev.link_path
    assert os.path.islink(link) and os.path.realpath(link) == dev.path
    dev.unplug()
    assert dev.path is None and not dev.plugged and not os.path.lexists(link)
    assert dev.inject_garbage(b"xyz") == b"xyz"
    assert dev.counters().bytes_dropped == 3  # nowhere to write while unplugged
    dev.replug()
    assert dev.counters().plugs == 2
    dev.stop()
    assert not os.path.exists(os.path.dirname(link))
