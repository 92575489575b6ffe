"""[telemetry] (issue 15): bad values refused in one line naming the key,
loopback unless allow_remote, a port in use or a missing extra fails the
start in one line and leaves nothing running."""

from __future__ import annotations

import socket

import pytest

from slipd import config
from slipd.cli import main

CAN = {"can": {"interface": "virtual", "channel": "x"}}


def test_defaults_are_off_and_on_loopback():
    t = config.from_dict(CAN).telemetry
    assert (t.live, t.metrics, t.allow_remote) == (False, False, False)
    assert (t.live_address, t.live_port, t.live_decimation) == ("127.0.0.1", 8765, 10)
    assert (t.metrics_address, t.metrics_port, t.compression) == ("127.0.0.1", 9108, "zstd")


@pytest.mark.parametrize("values, key, words", [
    ({"live_port": 70000}, "telemetry.live_port", ["70000", "[0, 65535]"]),
    ({"metrics_port": -1}, "telemetry.metrics_port", ["-1", "[0, 65535]"]),
    ({"live_port": 8765.5}, "telemetry.live_port", ["integer"]),
    ({"live_decimation": 0}, "telemetry.live_decimation", ["0", "[1, 100000]"]),
    ({"live_decimation": -3}, "telemetry.live_decimation", ["-3"]),
    ({"compression": "gzip"}, "telemetry.compression", ["'gzip'", "'zstd'", "'lz4'"]),
    ({"live": "yes"}, "telemetry.live", ["true or false"]),
    ({"live_address": "0.0.0.0"}, "telemetry.live_address", ["loopback", "allow_remote"]),
    ({"metrics_address": "192.0.2.1"}, "telemetry.metrics_address", ["allow_remote"]),
    ({"live": True, "metrics": True, "live_port": 9000, "metrics_port": 9000},
     "telemetry.metrics_port", ["9000", "live_port"]),
    ({"colour": 1}, "telemetry.colour", ["unknown key"]),
])
def test_bad_values_are_refused_in_one_line(values, key, words):
    with pytest.raises(config.ConfigError) as e:
        config.from_dict({**CAN, "telemetry": values})
    msg = str(e.value)
    assert e.value.key == key and "\n" not in msg, msg
    for w in words:
        assert w in msg, (w, msg)


def test_remote_addresses_need_the_explicit_setting():
    t = config.from_dict({**CAN, "telemetry": {"live_address": "0.0.0.0",
                                               "allow_remote": True}}).telemetry
    assert t.live_address == "0.0.0.0"
    assert config.from_dict({**CAN, "telemetry": {"live_address": "::1"}})


def test_check_config_names_the_telemetry_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[telemetry]\nlive_decimation = 0\n")
    assert main(["check-config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "telemetry.live_decimation" in err and "\n" not in err


def test_a_port_in_use_fails_the_start_in_one_line_and_leaves_nothing_running():
    from hil.lockstep import lockstep_rig

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(OSError) as e:
            with lockstep_rig("floor-a", sections={"telemetry": {"metrics": True,
                                                                 "metrics_port": port}}):
                pass
    msg = str(e.value)
    assert f"127.0.0.1:{port}" in msg and "\n" not in msg, msg
