"""The unit file, checked with systemd's own tools: `systemd-analyze verify`
after the documented install, `systemd-analyze security --offline=true`
exposure <= 2.0, and a system-call filter that (expanded by
`systemd-analyze syscall-filter`) still allows what the daemon needs."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "systemd" / "slipd.service"
INSTALL_PREFIX = "/opt/slipd"  # README: python3 -m venv /opt/slipd && .../pip install .

needs_systemd = pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                                   reason="systemd-analyze is not installed on this machine")


def _analyze(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["systemd-analyze", *args], capture_output=True, text=True,
                          timeout=120)


def test_the_documented_install_provides_execstart():
    text = UNIT.read_text()
    readme = (ROOT / "README.md").read_text()
    assert f"python3 -m venv {INSTALL_PREFIX}" in readme
    for line in text.splitlines():
        if line.startswith(("ExecStart=", "ExecStartPre=")):
            assert line.split("=", 1)[1].startswith(f"{INSTALL_PREFIX}/bin/slipd "), line


@needs_systemd
def test_unit_verifies_after_the_documented_install(tmp_path):
    # This environment is such an install (a venv with slipd pip-installed);
    # verify checks that ExecStart exists, so the unit names it at its prefix.
    prefix = Path(sys.executable).parent.parent
    assert (prefix / "bin" / "slipd").exists()
    unit = tmp_path / "slipd.service"
    unit.write_text(UNIT.read_text().replace(f"{INSTALL_PREFIX}/bin/", f"{prefix}/bin/"))
    p = _analyze("verify", str(unit))
    assert p.returncode == 0, p.stderr
    assert "slipd.service" not in p.stderr, p.stderr  # no warnings about the unit


@needs_systemd
def test_exposure_is_at_most_2():
    p = _analyze("security", "--offline=true", str(UNIT))
    m = re.search(r"Overall exposure level for slipd\.service: (\d+\.\d+)", p.stdout)
    assert m, p.stdout + p.stderr
    score = float(m.group(1))
    print(f"systemd-analyze security --offline=true: exposure {score}")
    assert score <= 2.0, p.stdout


def _expand(group: str) -> set[str]:
    out = _analyze("syscall-filter", group).stdout
    names: set[str] = set()
    for line in out.splitlines()[1:]:
        item = line.strip()
        if not item or item.startswith("#"):
            continue
        names |= _expand(item) if item.startswith("@") else {item}
    return names


@needs_systemd
def test_the_syscall_filter_allows_what_the_daemon_needs():
    allowed: set[str] = set()
    for line in UNIT.read_text().splitlines():
        if line.startswith("SystemCallFilter="):
            for item in line.split("=", 1)[1].split():
                deny = item.startswith("~")
                names = _expand(item.lstrip("~")) if item.lstrip("~").startswith("@") \
                    else {item.lstrip("~")}
                allowed = allowed - names if deny else allowed | names
    needed = {"sched_setscheduler", "sched_setaffinity", "mlockall", "setrlimit",  # real time
              "socket", "bind", "listen", "accept4", "getsockopt", "sendto", "recvfrom",
              "ioctl", "fchown", "chmod", "openat", "rename", "fsync", "epoll_wait",
              "clock_nanosleep", "futex", "mmap", "mprotect"}
    assert needed <= allowed, sorted(needed - allowed)
    assert not {"setuid", "setgroups", "capset", "chroot", "init_module"} & allowed


def test_unit_has_what_a_robot_needs():
    text = UNIT.read_text()
    for line in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "RuntimeDirectory=slipd",
                 "StateDirectory=slipd", "ConfigurationDirectory=slipd", "User=slipd",
                 "Group=slipd", "LimitRTPRIO=", "LimitMEMLOCK=infinity", "MemoryMax=",
                 "ProtectSystem=strict", "ProtectHome=yes", "PrivateTmp=yes",
                 "NoNewPrivileges=yes", "DevicePolicy=closed", "DeviceAllow=char-ttyUSB rw",
                 "SupplementaryGroups=dialout", "RestrictAddressFamilies=AF_UNIX AF_CAN"):
        assert line in text, line
    # No capability: the rlimits grant SCHED_FIFO and mlockall (see the unit's comment).
    assert "CapabilityBoundingSet=\n" in text and "RestrictRealtime=yes" not in text


def test_documentation_and_comments_point_at_what_exists():
    """Documentation= names files the README's install step puts there, and
    every README section a file under systemd/ cites is a README heading."""
    readme = (ROOT / "README.md").read_text()
    text = UNIT.read_text()
    docs = [u for line in text.splitlines() if line.startswith("Documentation=")
            for u in line.split("=", 1)[1].split()]
    assert docs
    install = re.search(r"install -Dm644 (.*?) -t /usr/share/doc/slipd/", readme)
    assert install, "the README's install step does not install the documentation"
    installed = {Path(p).name: p for p in install.group(1).split()}
    for url in docs:
        assert url.startswith("file:///usr/share/doc/slipd/"), url
        name = url.rsplit("/", 1)[1]
        assert name in installed and (ROOT / installed[name]).is_file(), url
    headings = set(re.findall(r"^## (.+)$", readme, re.M))
    cited = []
    for f in (ROOT / "systemd").iterdir():
        cited += re.findall(r'README, "([^"]+)"', f.read_text())
    assert cited and set(cited) <= headings, set(cited) - headings


def test_the_install_ships_an_operators_group_and_says_a_new_login_is_needed():
    import tomllib

    readme = (ROOT / "README.md").read_text()
    sysusers = (ROOT / "systemd" / "slipd.sysusers.conf").read_text()
    lines = [x.split() for x in sysusers.splitlines() if x and not x.startswith("#")]
    assert ["g", "slipd-operators", "-"] in lines and any(x[:2] == ["u", "slipd"] for x in lines)
    sup = [x for x in UNIT.read_text().splitlines() if x.startswith("SupplementaryGroups=")]
    assert "slipd-operators" in sup[0].split("=", 1)[1].split()
    example = tomllib.loads((ROOT / "etc" / "slipd.toml").read_text())["socket"]
    assert "slipd-operators" in example["control_gids"]
    assert example["control_group"] == "slipd-operators"
    assert "slipd.sysusers.conf" in readme and "usermod -aG slipd,slipd-operators" in readme
    assert "control_gids" in readme and "new logins only" in readme
    doc = (ROOT / "docs" / "real-robot.md").read_text()
    assert "control_gids" in doc and "new logins only" in doc


@pytest.mark.skipif(shutil.which("systemd-sysusers") is None, reason="no systemd-sysusers")
def test_sysusers_file_creates_the_user_and_groups(tmp_path):
    (tmp_path / "etc").mkdir()
    p = subprocess.run(["systemd-sysusers", f"--root={tmp_path}",
                        str(ROOT / "systemd" / "slipd.sysusers.conf")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    groups = (tmp_path / "etc" / "group").read_text()
    assert re.search(r"^slipd:", groups, re.M) and re.search(r"^slipd-operators:", groups, re.M)
    assert re.search(r"^slipd:", (tmp_path / "etc" / "passwd").read_text(), re.M)


@pytest.mark.parametrize("channel", ["can0", "can-left", "vcan.1", "can_2"])
def test_the_dropin_binds_to_the_configured_channels_device(tmp_path, channel):
    from slipd.cli import main
    from slipd.commands.systemd_dropin import DROPIN_NAME, device_unit

    if shutil.which("systemd-escape"):
        esc = subprocess.run(["systemd-escape", channel], capture_output=True, text=True)
        assert device_unit(channel) == f"sys-subsystem-net-devices-{esc.stdout.strip()}.device"
    cfg = tmp_path / "slipd.toml"
    cfg.write_text(f'[can]\ninterface = "socketcan"\nchannel = "{channel}"\n')
    out = tmp_path / "slipd.service.d"
    assert main(["systemd-dropin", "--config", str(cfg), "--directory", str(out)]) == 0
    text = (out / DROPIN_NAME).read_text()
    assert f"BindsTo={device_unit(channel)}\n" in text
    assert f"After={device_unit(channel)}\n" in text


def test_no_dropin_for_a_bus_that_is_not_a_network_interface(tmp_path, capsys):
    from slipd.cli import main

    cfg = tmp_path / "slipd.toml"
    cfg.write_text('[can]\ninterface = "virtual"\nchannel = "x"\n')
    assert main(["systemd-dropin", "--config", str(cfg), "--directory",
                 str(tmp_path / "d")]) == 0
    assert "not a SocketCAN" in capsys.readouterr().out and not (tmp_path / "d").exists()


@needs_systemd
def test_unit_with_its_dropin_verifies(tmp_path):
    from slipd.commands.systemd_dropin import DROPIN_NAME, dropin_text

    prefix = Path(sys.executable).parent.parent
    unit = tmp_path / "slipd.service"
    unit.write_text(UNIT.read_text().replace(f"{INSTALL_PREFIX}/bin/", f"{prefix}/bin/"))
    d = tmp_path / "slipd.service.d"
    d.mkdir()
    (d / DROPIN_NAME).write_text(dropin_text("can0", "/etc/slipd/slipd.toml"))
    p = _analyze("verify", str(unit))
    assert p.returncode == 0, p.stderr
    assert "slipd.service" not in p.stderr, p.stderr


BRIDGE_UNIT = ROOT / "systemd" / "slipd-ros2-bridge.service"


@needs_systemd
def test_bridge_unit_verifies_beside_the_daemons(tmp_path):
    prefix = Path(sys.executable).parent.parent
    for unit in (UNIT, BRIDGE_UNIT):  # BindsTo= / After= resolve to the daemon's unit
        (tmp_path / unit.name).write_text(
            unit.read_text().replace(f"{INSTALL_PREFIX}/bin/", f"{prefix}/bin/"))
    p = _analyze("verify", str(tmp_path / BRIDGE_UNIT.name))
    assert p.returncode == 0, p.stderr
    assert "slipd-ros2-bridge.service" not in p.stderr, p.stderr


@needs_systemd
def test_bridge_unit_exposure_is_at_most_2():
    p = _analyze("security", "--offline=true", str(BRIDGE_UNIT))
    m = re.search(r"Overall exposure level for slipd-ros2-bridge\.service: (\d+\.\d+)",
                  p.stdout)
    assert m, p.stdout + p.stderr
    print(f"systemd-analyze security --offline=true: exposure {m.group(1)}")
    assert float(m.group(1)) <= 2.0, p.stdout


def _unit_settings(path: Path) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in path.read_text().splitlines():
        if "=" in line and not line.startswith(("#", "[")):
            k, v = line.split("=", 1)
            out.setdefault(k, []).append(v)
    return out


def test_bridge_unit_is_bound_to_the_daemon_and_hardened_as_it_is():
    bridge, daemon = _unit_settings(BRIDGE_UNIT), _unit_settings(UNIT)
    assert bridge["BindsTo"] == ["slipd.service"] and bridge["After"] == ["slipd.service"]
    assert bridge["WantedBy"] == ["slipd.service"]
    assert bridge["ExecStart"][0].split()[:2] == [f"{INSTALL_PREFIX}/bin/slipd", "ros2-bridge"]
    # the daemon's sandbox where it applies (not its real-time rlimits, its
    # CAN and serial devices, nor its state directories)
    skip = {"Description", "Documentation", "After", "Type", "NotifyAccess", "ExecStart",
            "ExecStartPre", "WatchdogSec", "TimeoutStartSec", "User", "Group",
            "SupplementaryGroups", "RuntimeDirectory", "RuntimeDirectoryMode",
            "StateDirectory", "StateDirectoryMode", "ConfigurationDirectory",
            "ConfigurationDirectoryMode", "LimitRTPRIO", "LimitMEMLOCK", "MemoryMax",
            "DeviceAllow", "RestrictAddressFamilies", "SystemCallFilter", "WantedBy"}
    for key, values in daemon.items():
        if key not in skip:
            assert bridge.get(key) == values, key
    # DDS on loopback: UDP over IPv4, interface enumeration; no CAN, no IPv6
    families = bridge["RestrictAddressFamilies"][0].split()
    assert set(families) == {"AF_UNIX", "AF_INET", "AF_NETLINK"}
    assert bridge["IPAddressAllow"] == ["localhost"] and bridge["IPAddressDeny"] == ["any"]
    assert bridge["RestrictRealtime"] == ["yes"] and "LimitRTPRIO" not in bridge
    assert bridge["User"] == ["slipd-ros2"]
    assert set(bridge["SupplementaryGroups"][0].split()) == {"slipd", "slipd-operators"}
    sysusers = (ROOT / "systemd" / "slipd.sysusers.conf").read_text()
    assert any(x.split()[:2] == ["u", "slipd-ros2"] for x in sysusers.splitlines())
