"""Clients that attack or time the control socket, each run as a process of
its own (``python flood_clients.py MODE SOCKET ...``) so that they compete
with the daemon for the CPU, not for its interpreter.

[--as U:G]    run as uid U, gid G (started as root)
hold N        keep N connections open; every 0.2 s re-open those the server closed
zeros         one connection sending zero-length frames (64 KiB at a time) and
              reading whatever replies come back
pings         one connection sending pings pipelined (256 per write) and reading
              whatever replies come back
estops N      N rounds of: reset, a long plan (start a 240 m line, near limits.plan_max_mb) on one
              connection, then (0-150 ms later, while it plans) an estop on a
              fresh connection to the control socket (as slipctl estop does),
              timed from connect to reply; prints the
              latencies [s] as JSON on stdout
"""

from __future__ import annotations

import json
import os
import random
import socket
import struct
import sys
import time

import msgpack

from slipd.control.client import connect_unix, control_socket_path

HEADER = struct.Struct(">I")


def frame(cmd: str, args: dict | None = None, rid: int = 1) -> bytes:
    body = msgpack.packb({"v": 1, "id": rid, "cmd": cmd, "args": args or {}})
    return HEADER.pack(len(body)) + body


def connect(path: str, timeout: float = 5.0) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    connect_unix(s, path, timeout)
    return s


def read_reply(s: socket.socket, rid: int) -> dict:
    buf = bytearray()
    while True:
        chunk = s.recv(65536)
        if not chunk:
            raise ConnectionError("closed")
        buf += chunk
        while len(buf) >= 4:
            (n,) = HEADER.unpack_from(buf)
            if len(buf) < 4 + n:
                break
            reply = msgpack.unpackb(bytes(buf[4:4 + n]), raw=False)
            del buf[:4 + n]
            if reply.get("id") in (rid, None):
                return reply


def hold(path: str, n: int) -> None:
    socks: list[socket.socket | None] = [None] * n
    while True:
        for i, s in enumerate(socks):
            if s is not None:
                try:
                    s.setblocking(False)
                    if s.recv(4096) == b"":
                        raise ConnectionError
                except BlockingIOError:
                    continue
                except OSError:
                    pass
                s.close()
                socks[i] = None
            try:
                socks[i] = connect(path, 1.0)
            except OSError:
                socks[i] = None
        print("holding", flush=True)
        time.sleep(0.2)


def zeros(path: str) -> None:
    chunk = b"\0\0\0\0" * 16384
    while True:
        try:
            s = connect(path, 0.5)
            s.setblocking(False)
            while True:
                try:
                    s.send(chunk)
                except BlockingIOError:
                    time.sleep(0.001)
                try:
                    if s.recv(1 << 20) == b"":
                        break
                except BlockingIOError:
                    pass
        except OSError:
            time.sleep(0.01)


def pings(path: str) -> None:
    chunk = frame("ping") * 256
    while True:
        try:
            s = connect(path, 0.5)
            s.setblocking(False)
            while True:
                try:
                    s.send(chunk)
                except BlockingIOError:
                    time.sleep(0.001)
                try:
                    if s.recv(1 << 20) == b"":
                        break
                except BlockingIOError:
                    pass
        except OSError:
            time.sleep(0.01)


def estops(path: str, n: int) -> None:
    latencies = []
    outcomes: dict[str, int] = {}
    rng = random.Random(7)
    for i in range(n):
        with connect(path) as c:
            c.sendall(frame("reset", rid=1))
            read_reply(c, 1)
        planner = connect(path, 10.0)
        planner.sendall(frame("start", {"trajectory": {"type": "line", "length_m": 240.0}},
                              rid=2))
        time.sleep(rng.uniform(0.0, 0.15))
        t0 = time.monotonic()
        with connect(control_socket_path(path)) as e:
            e.sendall(frame("estop", rid=3))
            reply = read_reply(e, 3)
        latencies.append(time.monotonic() - t0)
        if not reply.get("ok"):
            raise SystemExit(f"estop {i} failed: {reply}")
        r = read_reply(planner, 2)
        key = "started" if r.get("ok") else r["error"]["message"].split(";")[0]
        outcomes[key] = outcomes.get(key, 0) + 1
        planner.close()
    json.dump({"latencies_s": latencies, "plan_outcomes": outcomes}, sys.stdout)


if __name__ == "__main__":
    argv = sys.argv[1:]
    if argv[0] == "--as":  # drop to uid:gid (from root) once imported
        uid, gid = (int(x) for x in argv[1].split(":"))
        os.setgroups([])
        os.setgid(gid)
        os.setuid(uid)
        argv = argv[2:]
    mode, sock_path = argv[0], argv[1]
    if mode == "hold":
        hold(sock_path, int(argv[2]))
    elif mode == "zeros":
        zeros(sock_path)
    elif mode == "pings":
        pings(sock_path)
    elif mode == "estops":
        estops(sock_path, int(argv[2]))
    else:
        raise SystemExit(f"unknown mode {mode}")
