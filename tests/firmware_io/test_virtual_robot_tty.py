"""`slipd virtual-robot &` on a terminal (the README's recipe): in the
background it neither stops on tty input ("Stopped (tty input)") nor takes
the shell's input; brought to the foreground it reads its commands."""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import textwrap
import time

import pytest

# A stand-in for an interactive shell: session leader with the pty as its
# controlling terminal, it starts the robot as a background job (its own
# process group), then on "fg" from the test hands it the foreground.
SHELL = textwrap.dedent("""
    import fcntl, os, subprocess, sys, termios
    fcntl.ioctl(0, termios.TIOCSCTTY, 0)
    robot = subprocess.Popen(sys.argv[2:], process_group=0)
    print("robot", robot.pid, flush=True)
    os.read(int(sys.argv[1]), 16)        # the test says "fg"
    os.tcsetpgrp(0, robot.pid)
    print("fg done", flush=True)
    robot.wait()
""")


def _state(pid: int) -> str:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0]


class _Pty:
    def __init__(self, master: int) -> None:
        self.fd, self.text = master, ""

    def read_until(self, what: str, timeout: float) -> str:
        end = time.monotonic() + timeout
        while what not in self.text and time.monotonic() < end:
            if select.select([self.fd], [], [], 0.1)[0]:
                try:
                    self.text += os.read(self.fd, 4096).decode(errors="replace")
                except OSError:
                    break
        return self.text


@pytest.mark.skipif(sys.version_info < (3, 11), reason="Popen(process_group=) is 3.11+")
def test_background_robot_leaves_the_terminal_alone(tmp_path):
    master, slave = os.openpty()
    go_r, go_w = os.pipe()
    robot_cmd = [sys.executable, "-P", "-m", "slipd.cli", "virtual-robot", "--floor", "floor-a",
                 "--can-interface", "virtual", "--can-channel", f"tty-{os.getpid()}",
                 "--imu-link", str(tmp_path / "imu0"), "--duration-s", "20"]
    shell = subprocess.Popen([sys.executable, "-c", SHELL, str(go_r), *robot_cmd], stdin=slave,
                             stdout=slave, stderr=slave, start_new_session=True,
                             pass_fds=(go_r,), cwd=tmp_path)
    os.close(slave)
    pty = _Pty(master)
    pid = None
    try:
        out = pty.read_until("ready", 30)
        assert "ready" in out, out
        pid = int(out.split("robot", 1)[1].split()[0])
        for _ in range(10):  # type-ahead while the "shell" is busy
            os.write(master, b"stats\n")
            time.sleep(0.1)
            assert _state(pid) != "T", "background robot stopped on tty input"
        assert "ok stats" not in pty.read_until("ok stats", 0.5)  # nor took the input
        os.write(go_w, b"fg")
        out = pty.read_until("ok stats", 5)
        assert "fg done" in out and "ok stats {" in out, out  # in the foreground it reads
        assert _state(pid) != "T"
    finally:
        if pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        shell.kill()
        shell.wait(10)
        os.close(master)
        os.close(go_r)
        os.close(go_w)
