"""Configuration: defaults, the shipped example, errors naming key / value /
range, python-can's own configuration, and `slipd check-config`."""

from __future__ import annotations

from pathlib import Path

import pytest

from slipd import config
from slipd.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "etc" / "slipd.toml"


def test_defaults_are_valid():
    cfg = config.from_dict({"can": {"interface": "virtual", "channel": "x"}})
    assert cfg.loop.rate_hz == 1000.0
    assert cfg.rbf_layout().n_nodes == 16
    assert cfg.gains().kv.tolist() == [50.0, 50.0]


def test_example_config_is_valid():
    cfg = config.load(EXAMPLE)
    assert cfg.stop == config.StopConfig()  # the example spells out the defaults
    assert cfg.compensation == config.CompensationConfig()
    assert cfg.can.interface == "socketcan" and cfg.can.channel == "can0"
    assert cfg.drives.left_node_id == 0 and cfg.drives.right_node_id == 1
    assert cfg.imu.protocol == "wit"


def _example_section(text: str, name: str) -> str:
    import re

    m = re.search(rf"^\[{re.escape(name)}\]", text, re.MULTILINE)
    assert m is not None, f"etc/slipd.toml has no [{name}]"
    nxt = re.search(r"^\[", text[m.end():], re.MULTILINE)
    return text[m.start():m.end() + (nxt.start() if nxt else len(text))]


def test_example_config_names_every_key():
    """etc/slipd.toml spells out (or comments) every key of every section:
    a key that is not there is one an operator never hears of."""
    import dataclasses
    import re

    text = EXAMPLE.read_text()
    missing = []
    defaults = config.Config()
    for section in dataclasses.fields(defaults):
        value = getattr(defaults, section.name)
        if not dataclasses.is_dataclass(value):
            continue  # source: where the configuration came from
        body = _example_section(text, section.name)
        missing += [f"{section.name}.{f.name}" for f in dataclasses.fields(value)
                    if not re.search(rf"^#? ?{f.name} = ", body, re.MULTILINE)
                    and f"[{section.name}.{f.name}]" not in text]  # a table: [controller.gains]
    assert missing == []


@pytest.mark.parametrize("doc, key, words", [
    ({"loop": {"rate_hz": 5000}}, "loop.rate_hz", ["5000", "[100, 2000]", "Hz"]),
    ({"loop": {"rate_hz": 50}}, "loop.rate_hz", ["50", "[100, 2000]"]),
    ({"loop": {"rate_hz": "fast"}}, "loop.rate_hz", ["'fast'", "number"]),
    ({"robot": {"wheel_radius_m": 0}}, "robot.wheel_radius_m", ["0", "(0, 2]", "m"]),
    ({"drives": {"left_node_id": 64}}, "drives.left_node_id", ["64", "[0, 63]"]),
    ({"drives": {"left_node_id": 1.5}}, "drives.left_node_id", ["1.5", "integer"]),
    ({"drives": {"right_node_id": 0}}, "drives.right_node_id", ["differ"]),
    ({"drives": {"left_direction": 2}}, "drives.left_direction", ["2", "1, -1"]),
    ({"drives": {"velocity_unit": "rad/s"}}, "drives.velocity_unit",
     ["'rad/s'", "'increments_per_s'", "'0.001rpm'", "'from_drive'"]),
    ({"imu": {"on_stale": "ignore"}}, "imu.on_stale", ["'ignore'", "'fault'", "'degrade'"]),
    ({"imu": {"baudrate": 12345}}, "imu.baudrate", ["12345", "921600"]),
    ({"imu": {"required_at_start": "yes"}}, "imu.required_at_start", ["true or false"]),
    ({"loop": {"bogus": 1}}, "loop.bogus", ["unknown key", "rate_hz"]),
    ({"nonsense": {}}, "nonsense", ["unknown section"]),
    ({"controller": {"gains": {"kv": -1}}}, "controller.gains", ["kv", "-1"]),
    ({"controller": {"gains": {"kv": 1e6}}}, "controller.gains", ["kv", "(0, 1000]"]),
    ({"controller": {"gains": {"phi": 0}}}, "controller.gains", ["phi", "[0.0001, 10]"]),
    ({"controller": {"gains": {"kv": 150}, "gain_ranges": {"kv": [20, 120]}}},
     "controller.gains", ["kv=150", "[20, 120]", "controller.gain_ranges"]),
    ({"controller": {"gain_ranges": {"kv": [0, 2000]}}}, "controller.gain_ranges",
     ["kv", "within (0, 1000]"]),
    ({"controller": {"gain_ranges": {"kv": [50, 20]}}}, "controller.gain_ranges", ["lo <= hi"]),
    ({"controller": {"gain_ranges": {"kv": "20-50"}}}, "controller.gain_ranges", ["[lo, hi]"]),
    ({"controller": {"kind": "magic"}}, "controller.kind", ["'magic'", "'nn'"]),
    ({"limits": {"weight_norm_max": 50}}, "limits.weight_norm_max", ["50", "w_max"]),
    ({"rbf": {"levels": 5}}, "rbf.levels", ["128"]),
    ({"drives": {"watchdog_timeout_s": 0.002}}, "drives.watchdog_timeout_s", ["5 loop periods"]),
    ({"can": {"bitrate": 5}}, "can.bitrate", ["5", "bit/s"]),
    # the receive modes went: the loop is the one receiver; the key says so
    ({"can": {"interface": "virtual", "receive": "thread"}}, "can.receive",
     ["removed", "one receiver", "delete this line"]),
    ({"can": {"interface": "virtual", "receive": "loop"}}, "can.receive", ["delete this line"]),
    ({"imu": {"receive": "thread"}}, "imu.receive", ["removed", "delete this line"]),
    ({"stop": {"imu": 2}}, "stop.imu", ["2", "0, 1"]),
    ({"stop": {"drive": 1}}, "stop.drive", ["unknown key", "imu", "tracking"]),
    ({"stop": {"decel_max_mps2": 0}}, "stop.decel_max_mps2", ["0", "(0, 50]", "m/s^2"]),
    ({"stop": {"decel_min_mps2": 3.0}}, "stop.decel_min_mps2", ["3", "decel_max_mps2"]),
    ({"stop": {"max_duration_s": 0.1}}, "stop.max_duration_s", ["0.1", "stop_settle_s"]),
    ({"stop": {"divergence_m": -1}}, "stop.divergence_m", ["-1", "(0, 10]"]),
    ({"governor": {"probe_accept": 1.5}}, "governor.probe_accept", ["1.5", "(0, 1]"]),
    ({"governor": {"mu_assured": 0}}, "governor.mu_assured", ["0", "(0, 5]"]),
    ({"governor": {"probing": "on"}}, "governor.probing", ["true or false"]),
    ({"governor": {"grip_hold_m": -1}}, "governor.grip_hold_m", ["-1", "[0, 100]", "m"]),
    ({"governor": {"map_cell_m": 0}}, "governor.map_cell_m", ["0", "[0.01, 10]", "m"]),
    ({"governor": {"traction_map": 1}}, "governor.traction_map", ["true or false"]),
])
def test_errors_name_key_value_and_range(doc, key, words):
    doc = {"can": {"interface": "virtual", "channel": "x"}, **doc}
    with pytest.raises(config.ConfigError) as exc:
        config.from_dict(doc)
    assert exc.value.key == key
    msg = str(exc.value)
    assert msg.startswith(key) and "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_one_rule_for_every_numeric_key():
    """A number written as a string is refused under every key that takes a
    number, the gains included (``kv = "50"`` as ``heartbeat_timeout_s =
    "0.5"``)."""
    import dataclasses

    from slipd.gains import GAIN_DOCS

    defaults = config.Config()
    accepted = []
    for section in dataclasses.fields(defaults):
        value = getattr(defaults, section.name)
        if not dataclasses.is_dataclass(value):
            continue
        for f in dataclasses.fields(value):
            if f.metadata.get("lo") is None or f.metadata.get("choices") is not None:
                continue
            default = getattr(value, f.name)
            try:
                config.from_dict({section.name: {f.name: str(default if default is not None
                                                             else f.metadata["lo"])}})
            except config.ConfigError as exc:
                assert exc.key == f"{section.name}.{f.name}"
            else:
                accepted.append(f"{section.name}.{f.name}")
    for name in GAIN_DOCS:
        try:
            config.from_dict({"controller": {"gains": {name: "1"}}})
        except config.ConfigError as exc:
            assert exc.key == "controller.gains" and "not a str" in str(exc)
        else:
            accepted.append(f"controller.gains.{name}")
    assert accepted == []


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[loop\nrate_hz = 1")
    with pytest.raises(config.ConfigError, match="not valid TOML"):
        config.load(p)
    with pytest.raises(config.ConfigError, match="cannot read"):
        config.load(tmp_path / "missing.toml")


def test_python_can_configuration_honoured(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    cfg = config.from_dict({})
    can = cfg.can_bus_config()
    assert can["interface"] == "virtual" and can["channel"] == "from-env"
    # explicit keys win over python-can's sources
    cfg = config.from_dict({"can": {"channel": "explicit"}})
    assert cfg.can_bus_config()["channel"] == "explicit"


def test_no_can_interface_anywhere(monkeypatch, tmp_path):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(config.ConfigError) as exc:
        config.from_dict({}).can_bus_config()
    assert exc.value.key == "can.interface"


def test_replace_revalidates():
    cfg = config.from_dict({"can": {"interface": "virtual", "channel": "x"}})
    assert config.replace(cfg, loop={"rate_hz": 500}).loop.rate_hz == 500
    with pytest.raises(config.ConfigError):
        config.replace(cfg, loop={"rate_hz": 1e6})


def test_check_config_cli(tmp_path, capsys):
    import grp

    # The example names the install's group (systemd/slipd.sysusers.conf);
    # where it does not exist, check-config says so and how to make it.
    try:
        grp.getgrnam("slipd-operators")
    except KeyError:
        assert main(["check-config", str(EXAMPLE)]) == 2
        err = capsys.readouterr().err
        assert "'slipd-operators' does not exist" in err and "sysusers" in err
        example = tmp_path / "slipd.toml"
        example.write_text(EXAMPLE.read_text().replace('"slipd-operators"',
                                                       repr(grp.getgrgid(0).gr_name)))
    else:
        example = EXAMPLE
    assert main(["check-config", str(example)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"ok: {example}") and "socketcan can0" in out
    bad = tmp_path / "bad.toml"
    bad.write_text("[loop]\nrate_hz = 5000\n")
    assert main(["check-config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "loop.rate_hz" in err and "5000" in err and "[100, 2000]" in err


def test_run_cli_config_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[imu]\non_stale = 'maybe'\n")
    assert main(["run", "--config", str(bad)]) == 2
    assert "imu.on_stale" in capsys.readouterr().err


def test_run_waits_for_a_missing_imu_then_fails_in_one_line(tmp_path):
    import subprocess
    import sys
    import time

    missing = tmp_path / "imu0"
    cfg = tmp_path / "slipd.toml"
    cfg.write_text(f"""
[can]
interface = "virtual"
channel = "imu-wait-{tmp_path.name}"
[imu]
port = "{missing}"
open_timeout_s = 0.5
[loop]
realtime_priority = 0
lock_memory = false
[state]
directory = "{tmp_path / 'state'}"
[socket]
enabled = false
""")
    assert config.load(cfg).imu.open_timeout_s == 0.5
    assert config.load(EXAMPLE).imu.open_timeout_s == 5.0  # the default: a few seconds
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-P", "-m", "slipd.cli", "run", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert time.monotonic() - t0 >= 0.5
    assert p.returncode == 1, p.stderr
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("slipd run: ") and str(missing) in last, p.stderr
    assert "does not exist (waited 0.5 s)" in last, p.stderr


def test_governor_probing_keys_reach_the_governor():
    cfg = config.from_dict({"can": {"interface": "virtual", "channel": "x"},
                            "governor": {"probing": False, "mu_assured": 0.03,
                                         "grip_hold_m": 2.0, "probe_jerk_mps3": 8.0}})
    gp = cfg.governor_params()
    got = (gp.probing, gp.mu_assured, gp.grip_hold_m, gp.probe_jerk_mps3)
    assert got == (False, 0.03, 2.0, 8.0)
    assert config.from_dict({"can": {"interface": "virtual", "channel": "x"}}
                            ).governor_params().probing is True


def test_control_ids_may_be_names():
    """socket.control_gids = ["slipd-operators"] (the install's group) is a
    configuration; the names become ids when the daemon starts."""
    import grp
    import pwd

    from slipd.control.server import policy_from

    cfg = config.from_dict({"socket": {"control_gids": ["slipd-operators", 5],
                                       "control_uids": ["root", 7]}})
    assert cfg.socket.control_gids == ["slipd-operators", 5]
    for bad in ([-1], [True], [""], "slipd-operators", [1.5]):
        with pytest.raises(config.ConfigError) as e:
            config.from_dict({"socket": {"control_gids": bad}})
        assert e.value.key == "socket.control_gids" and "ids >= 0 or names" in str(e.value)
    root_group = grp.getgrgid(0).gr_name
    p = policy_from([pwd.getpwuid(0).pw_name], [root_group, 5])
    assert p.control_uids == frozenset({0}) and p.control_gids == frozenset({0, 5})
    with pytest.raises(ValueError, match="does not exist"):
        policy_from([], ["no-such-group-slipd"])
