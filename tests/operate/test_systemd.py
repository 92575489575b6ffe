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
