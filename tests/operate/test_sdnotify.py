import os
import socket

from slipd.sdnotify import Notifier


def test_messages_reach_the_notify_socket(tmp_path, monkeypatch):
    path = str(tmp_path / "notify")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(path)
    rx.settimeout(2)
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    n = Notifier(path)
    assert n.watchdog_period_s == 2.0
    assert n.ready("drives answered")
    assert rx.recv(100) == b"READY=1\nSTATUS=drives answered"
    n.watchdog()
    assert rx.recv(100) == b"WATCHDOG=1"
    n.status("RUNNING line")
    assert rx.recv(100) == b"STATUS=RUNNING line"
    n.close()
    rx.close()


def test_outside_systemd_it_does_nothing(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    n = Notifier()
    assert not n.enabled and not n.ready() and n.watchdog_period_s == 0.0
