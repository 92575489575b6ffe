"""Position fixes over UDP (``[position] udp = "host:port"``, or ``slipd run
--position-fix-udp``): one msgpack map per datagram, from a localiser on this
machine or, with ``[position] allow_remote``, on another one.

The datagram::

    {"x_m": float, "y_m": float,          # world frame [m]
     "age_s": float,                      # one time base of three, see below
     "sigma_m": float,                    # optional: 1-sigma [m], in [0.001, 100];
                                          # default estimation.position_fix_noise_m
     "seq": int}                          # optional, ignored

Time base, exactly one of:

- ``age_s``: seconds from the instant the fix was measured to the sending
  of this datagram (>= 0). Needs no shared clock: what a localiser on
  another computer sends. The network's transit time (well under 1 ms on a
  LAN) is not added.
- ``t_realtime_s``: the measurement's CLOCK_REALTIME (Unix) time. Only
  with the clocks synchronised (chrony or PTP) to within
  ``[position] max_clock_offset_s``.
- ``t_monotonic_s``: the measurement's CLOCK_MONOTONIC time: the same
  machine only (what ``slipd virtual-robot --position-fix-udp`` sends).

A fix older than ``estimation.fix_max_age_s`` (stale) or stamped more than
``max_clock_offset_s`` after now (future: the sender's clock runs ahead) is
refused; each is counted (status: ``position_udp``), as are datagrams that
are not such a map and fixes the supervisor refuses (outside the workspace,
sigma out of range).
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

TIME_BASES = ("age_s", "t_realtime_s", "t_monotonic_s")
MAX_DATAGRAM = 512


class FixRefused(ValueError):
    """A datagram that is not used; ``kind`` is the counter it goes to."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def _number(doc: Mapping[str, Any], key: str) -> float:
    v = doc.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise FixRefused("malformed", f"{key}={v!r} must be a finite number")
    return float(v)


def parse_fix(doc: Any, now_s: float, wall_now_s: float, max_age_s: float,
              max_offset_s: float) -> tuple[float, float, float, float | None]:
    """(x_m, y_m, t_s on the daemon's clock whose now is ``now_s``, sigma_m)
    of one decoded datagram; FixRefused otherwise. ``wall_now_s`` is
    CLOCK_REALTIME now."""
    if not isinstance(doc, dict):
        raise FixRefused("malformed", "a fix must be a map")
    bases = [k for k in TIME_BASES if k in doc]
    if len(bases) != 1:
        raise FixRefused("malformed", f"a fix needs exactly one of {', '.join(TIME_BASES)}; "
                         f"got {bases or 'none'}")
    x, y = _number(doc, "x_m"), _number(doc, "y_m")
    sigma = None if doc.get("sigma_m") is None else _number(doc, "sigma_m")
    base = bases[0]
    stamp = _number(doc, base)
    if base == "age_s":
        age = stamp
    elif base == "t_realtime_s":
        age = wall_now_s - stamp
    else:
        age = now_s - stamp
    if age < -max_offset_s:
        raise FixRefused("future", f"{base}={stamp!r} is {-age:.3g} s in the future "
                         f"(more than [position] max_clock_offset_s = {max_offset_s:g} s)")
    if age > max_age_s:
        raise FixRefused("stale", f"{base}={stamp!r} is {age:.3g} s old (more than "
                         f"estimation.fix_max_age_s = {max_age_s:g} s)")
    # within the clocks' offset a fix a little "ahead" is one taken now
    return x, y, now_s - max(age, 0.0), sigma


class FixListener:
    """Receives fixes on a UDP address and hands them to ``sink(x_m, y_m,
    t_s, sigma_m)`` (Supervisor.position_fix), on a thread of its own."""

    def __init__(self, addr: str, port: int, sink: Callable[..., Any],
                 clock: Callable[[], float], max_age_s: float, max_offset_s: float,
                 wall_clock: Callable[[], float] = time.time) -> None:
        import msgpack

        self._unpack = msgpack.unpackb
        family = socket.AF_INET6 if ":" in addr else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.bind((addr, port))
        self.sock.settimeout(0.2)
        self.address = f"{addr}:{self.sock.getsockname()[1]}"
        self.sink, self.clock, self.wall_clock = sink, clock, wall_clock
        self.max_age_s, self.max_offset_s = max_age_s, max_offset_s
        self.counts = {"received": 0, "used": 0, "stale": 0, "future": 0, "malformed": 0,
                       "refused": 0}
        self.last_refusal = ""
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="slipd-fix-udp", daemon=True)
        self.thread.start()

    def handle(self, data: bytes) -> None:
        """One datagram (the thread calls this; tests may too)."""
        self.counts["received"] += 1
        try:
            try:
                doc = self._unpack(data, raw=False)
            except Exception:  # noqa: BLE001 - msgpack raises several types
                raise FixRefused("malformed", "not a msgpack map") from None
            x, y, t, sigma = parse_fix(doc, self.clock(), self.wall_clock(), self.max_age_s,
                                       self.max_offset_s)
            try:
                self.sink(x, y, t, sigma)
            except Exception as exc:  # noqa: BLE001 - the supervisor's one-line refusal
                raise FixRefused("refused", str(exc)) from None
        except FixRefused as exc:
            self.counts[exc.kind] += 1
            self.last_refusal = f"{exc.kind}: {exc}"
            return
        self.counts["used"] += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError:
                return
            self.handle(data)

    def status(self) -> dict[str, Any]:
        return {"address": self.address, **self.counts, "last_refusal": self.last_refusal}

    def close(self) -> None:
        self._stop.set()
        self.sock.close()
        self.thread.join(1.0)


def parse_address(text: str, allow_remote: bool = False, *, any_port: bool = True,
                  remote_hint: str = "fixes from other machines need [position] "
                                     "allow_remote = true") -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT``, ``localhost:PORT``) -> (address, port).

    A loopback address unless ``allow_remote``; port 0 (the system picks a
    free one, for a listener) only with ``any_port``; a sender passes
    ``any_port=False``. ValueError with a one-line reason otherwise
    (``remote_hint`` follows the refusal of a non-loopback address)."""
    import ipaddress

    host, sep, port_text = text.strip().rpartition(":")
    if not sep or not host:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    host = host.strip("[]")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        raise ValueError(f"{host!r} is not an IP address (e.g. 127.0.0.1)") from None
    if not addr.is_loopback and not allow_remote:
        raise ValueError(f"refusing non-loopback address {host}: {remote_hint}")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"bad UDP port {port_text!r}") from None
    lowest = 0 if any_port else 1
    if not lowest <= port < 65536:
        raise ValueError(f"UDP port must be {lowest}..65535"
                         f"{' (0: any free one)' if any_port else ''}, got {port}")
    return str(addr), port


__all__ = ["FixListener", "FixRefused", "TIME_BASES", "parse_address", "parse_fix"]
