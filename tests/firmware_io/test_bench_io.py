"""bench/io.py runs and computes the documented bus load; CAN frame bit counts."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_io.bus import can_frame_bits

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "bench" / "io.py"


def _load_bench():
    spec = importlib.util.spec_from_file_location("bench_io", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("n", "extended", "stuffing", "bits"),
    [
        (0, False, True, 55),
        (4, False, True, 95),
        (8, False, True, 135),
        (8, False, False, 111),
        (8, True, True, 160),
        (0, True, False, 67),
    ],
)
def test_can_frame_bits(n, extended, stuffing, bits):
    assert can_frame_bits(n, extended=extended, stuffing=stuffing) == bits


def test_can_frame_bits_range():
    with pytest.raises(ValueError):
        can_frame_bits(9)


def test_bus_load_figures():
    load = _load_bench().bus_load(1_000_000)
    # per axis: 1 kHz x 135 (torque, 8 B as ODrive's DBC says) + 1 kHz x 135 (encoder, 8 B)
    # + 10 Hz x 135 (heartbeat)
    assert load["total_bits_per_s"] == 2 * (1000 * 135 + 1000 * 135 + 10 * 135)
    assert load["percent"] == pytest.approx(54.27)
    assert load["percent_unstuffed"] == pytest.approx(44.622)
    assert load["frames_per_s"] == 4020
    # 1 kHz on two axes does not fit a 500 kbit/s bus (worst-case stuffing)
    assert _load_bench().bus_load(500_000)["percent"] == pytest.approx(108.54)


def test_bench_cli_writes_json(tmp_path):
    out = tmp_path / "io.json"
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)  # the script must find firmware_io from a checkout
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--seconds", "0.06", "--json", str(out)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert "CAN bus load" in proc.stdout and "54.27%" in proc.stdout
    data = json.loads(out.read_text())
    assert data["can_codec"]["decode_msgs_per_s"] > 1000
    assert data["wit_parser"]["packets_per_s_chunked"] > 1000
    assert data["bus_load"]["percent"] == pytest.approx(54.27)


def test_cia402_bus_load_measured_on_the_rig_is_the_computed_one():
    """bench/io.py --cia402: the frames a lockstep rig puts on the bus with two
    virtual CiA 402 nodes at 1 kHz are 60-80 % of 1 Mbit/s (the issue's
    figure) and what firmware_io.cia402.busload computes."""
    r = _load_bench().cia402_bus_load(1000.0, 1_000_000, 0.2)
    assert 60.0 <= r["measured_percent_unstuffed"] <= r["measured_percent"] <= 80.0, r
    assert abs(r["measured_percent"] - r["computed_percent"]) < 0.5, r
    assert r["frames_per_s_by_kind"]["SYNC"] == 1000.0
    kinds = r["frames_per_s_by_kind"]
    # two TPDOs per axis per SYNC, and each node's DC link voltage 0x6079 in a
    # TPDO of its own every 100 SYNCs (drives.health_poll_period_s = 0.1 s)
    assert kinds["RPDO"] == 2000.0 and kinds["TPDO"] == 4000.0 + 2 * 10.0
