"""systemd/80-slipd-can0.network: only keys systemd.network(5) defines for
[Match] and [CAN], the bitrate of etc/slipd.toml, and a bus-off restart."""

from __future__ import annotations

import configparser
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[2]
# systemd.network(5), systemd 252: the [CAN] section's settings.
CAN_KEYS = {"BitRate", "SamplePoint", "TimeQuantaNSec", "PropagationSegment",
            "PhaseBufferSegment1", "PhaseBufferSegment2", "SyncJumpWidth", "DataBitRate",
            "DataSamplePoint", "DataTimeQuantaNSec", "DataPropagationSegment",
            "DataPhaseBufferSegment1", "DataPhaseBufferSegment2", "DataSyncJumpWidth",
            "FDMode", "FDNonISO", "RestartSec", "Termination", "TripleSampling",
            "BusErrorReporting", "ListenOnly", "Loopback", "OneShot", "PresumeAck",
            "ClassicDataLengthCode"}


def _si(value: str) -> float:
    v = value.strip()
    for suffix, scale in (("M", 1e6), ("K", 1e3), ("k", 1e3)):
        if v.endswith(suffix):
            return float(v[:-1]) * scale
    return float(v)


def test_network_file_sets_can0_as_slipd_expects() -> None:
    ini = configparser.ConfigParser(strict=True, interpolation=None)
    ini.optionxform = str  # type: ignore[assignment,method-assign]  # keys are case-sensitive
    ini.read(ROOT / "systemd" / "80-slipd-can0.network")
    assert set(ini.sections()) == {"Match", "CAN"}
    assert dict(ini["Match"]) == {"Name": "can0"}
    can = dict(ini["CAN"])
    assert set(can) <= CAN_KEYS, set(can) - CAN_KEYS
    config = tomllib.loads((ROOT / "etc" / "slipd.toml").read_text())
    assert _si(can["BitRate"]) == config["can"]["bitrate"] == 1_000_000
    assert config["can"]["channel"] == "can0"
    assert can["RestartSec"] == "100ms"
    assert can["BusErrorReporting"] == "yes"
    assert 75.0 <= float(can["SamplePoint"].rstrip("%")) <= 90.0
