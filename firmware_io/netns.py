"""Network-namespace helpers for running python-can ``udp_multicast`` safely.

python-can's ``udp_multicast`` interface is a CAN bus between processes made
of UDP multicast datagrams. It must only ever run inside a private network
namespace whose only interface is loopback (BRIEF section 5): never on the
machine's real interfaces. This module checks that, and builds the
``unshare -n`` command line that creates such a namespace with the multicast
route on ``lo``.

Interfaces are listed with ``socket.if_nameindex()`` (netlink, the calling
process's namespace). ``/sys/class/net`` is *not* used: it shows the
namespace of whoever mounted sysfs, so inside ``unshare -n`` it still lists
the host's interfaces.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
from collections.abc import Sequence

MULTICAST_ROUTE = "239.0.0.0/8"
# python-can's UdpMulticastBus.DEFAULT_GROUP_IPv4 (administratively scoped).
DEFAULT_IPV4_GROUP = "239.74.163.2"
MULTICAST_INTERFACES = frozenset({"udp_multicast"})


class MulticastIsolationError(RuntimeError):
    """``udp_multicast`` requested outside a loopback-only network namespace."""


def network_interfaces() -> tuple[str, ...]:
    """Names of the network interfaces in this process's network namespace."""
    return tuple(name for _, name in socket.if_nameindex())


def loopback_only() -> bool:
    """True if the only interface in this network namespace is ``lo``."""
    return network_interfaces() == ("lo",)


def check_multicast_isolation(can_interface: str) -> None:
    """Raise :class:`MulticastIsolationError` if ``can_interface`` sends
    multicast and this process can reach an interface other than ``lo``."""
    if can_interface not in MULTICAST_INTERFACES:
        return
    names = network_interfaces()
    if names != ("lo",):
        raise MulticastIsolationError(
            f"refusing CAN interface {can_interface!r}: it sends UDP multicast and this "
            f"network namespace has interfaces {', '.join(names) or 'none'}; run inside "
            "'unshare -n' with only lo (see firmware_io.netns.isolated_command)"
        )


def unshare_available(timeout_s: float = 10.0) -> tuple[bool, str]:
    """Whether ``unshare -n`` works here (needs root or user namespaces).

    Returns ``(ok, reason)``; ``reason`` is a one-line explanation when not ok.
    """
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            return False, f"{tool} is not installed"
    try:
        proc = subprocess.run(
            ["unshare", "-n", "sh", "-c", _SETUP + " && true"],
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"unshare -n failed: {' '.join(str(exc).split())}"
    if proc.returncode != 0:
        err = " ".join(proc.stderr.split()) or f"exit status {proc.returncode}"
        return False, f"unshare -n is not permitted here: {err}"
    return True, ""


_SETUP = f"ip link set lo up && ip route add {MULTICAST_ROUTE} dev lo"


def isolated_command(argv: Sequence[str]) -> list[str]:
    """``argv`` wrapped to run in a new network namespace with only ``lo``
    up and the multicast route ``239.0.0.0/8`` on it.

    ``subprocess.run(isolated_command([sys.executable, "script.py"]))``.
    """
    if not argv:
        raise ValueError("argv must not be empty")
    return ["unshare", "-n", "sh", "-c", _SETUP + ' && exec "$@"', "sh", *argv]


def run_isolated(argv: Sequence[str], timeout_s: float, *,
                 cwd: str | os.PathLike[str] | None = None,
                 env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``argv`` in a new network namespace (:func:`isolated_command`) in a
    session of its own, text output captured. Past ``timeout_s`` the whole
    session is killed, the processes ``argv`` started included (a virtual
    robot of a test that hung outlived ``subprocess.run``'s kill of the
    direct child), and ``subprocess.TimeoutExpired`` carries what it printed."""
    proc = subprocess.Popen(isolated_command(argv), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=cwd, env=env,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise subprocess.TimeoutExpired(proc.args, timeout_s, out, err) from None
    finally:
        if proc.poll() is None:  # interrupted otherwise (KeyboardInterrupt)
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


__all__ = [
    "DEFAULT_IPV4_GROUP",
    "MULTICAST_INTERFACES",
    "MULTICAST_ROUTE",
    "MulticastIsolationError",
    "check_multicast_isolation",
    "isolated_command",
    "loopback_only",
    "network_interfaces",
    "run_isolated",
    "unshare_available",
]
