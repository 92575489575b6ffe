"""slipctl and slipd as a user meets them in a shell: output into a pipe
that closes early (``| head``) ends without a traceback, a --socket that
names a file which is no socket says so, and `slipd run --config` explains
itself."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

SLIPCTL = str(Path(sys.executable).parent / "slipctl")
SLIPD = str(Path(sys.executable).parent / "slipd")
ROOT = Path(__file__).resolve().parents[2]


def _into_a_closed_pipe(cmd: list[str]) -> subprocess.CompletedProcess:
    """Run ``cmd`` with stdout a pipe whose reader has gone: its first write
    fails with EPIPE, as behind ``| head`` once head has exited."""
    r, w = os.pipe()
    os.close(r)
    try:
        return subprocess.run(cmd, stdout=w, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(w)


def test_slipctl_status_into_a_closed_pipe(daemon):
    p = _into_a_closed_pipe([SLIPCTL, "--socket", str(daemon.socket), "status"])
    assert "Traceback" not in p.stderr and "BrokenPipeError" not in p.stderr, p.stderr
    assert p.returncode == 141  # what a shell reports for SIGPIPE


def _example_config(tmp_path) -> str:
    """etc/slipd.toml, its operators' group replaced by one this machine has
    where the install's group (systemd/slipd.sysusers.conf) does not exist."""
    import grp

    example = ROOT / "etc" / "slipd.toml"
    try:
        grp.getgrnam("slipd-operators")
        return str(example)
    except KeyError:
        out = tmp_path / "slipd.toml"
        out.write_text(example.read_text().replace('"slipd-operators"',
                                                   repr(grp.getgrgid(0).gr_name)))
        return str(out)


@pytest.mark.parametrize(("cmd", "code"), [
    ([SLIPD, "check-config", "EXAMPLE"], 141),
    ([SLIPD, "check-config", "--dump", "EXAMPLE"], 141),
    ([SLIPD, "fault-codes"], 141),
    ([SLIPD, "--help"], 0),  # argparse drops a failed help write itself
    ([SLIPCTL, "--help"], 0),
])
def test_slipd_output_into_a_closed_pipe(cmd, code, tmp_path):
    cmd = [_example_config(tmp_path) if a == "EXAMPLE" else a for a in cmd]
    p = _into_a_closed_pipe(cmd)
    assert "Traceback" not in p.stderr and "BrokenPipeError" not in p.stderr, p.stderr
    assert p.returncode == code


def test_a_socket_path_that_is_a_regular_file(tmp_path):
    f = tmp_path / "passwd"
    f.write_text("root:x:0:0::/root:/bin/sh\n")
    p = subprocess.run([SLIPCTL, "--socket", str(f), "status"], capture_output=True, text=True,
                       timeout=30)
    assert p.returncode == 3
    assert p.stderr.strip() == (f"slipctl: {f} is not a socket (a regular file): --socket or "
                                "$SLIPD_SOCKET point elsewhere")
    assert "stale" not in p.stderr


def test_a_stale_socket_is_still_called_stale(tmp_path):
    import socket

    path = tmp_path / "slipd.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(path))
    s.close()  # bound, never listening: what a daemon that died leaves
    p = subprocess.run([SLIPCTL, "--socket", str(path), "status"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 3 and "a stale socket" in p.stderr


def test_run_config_has_help_and_shows_its_default():
    p = subprocess.run([SLIPD, "run", "--help"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0
    text = " ".join(p.stdout.split())
    assert "--config PATH the configuration file (TOML; default /etc/slipd/slipd.toml" in text
