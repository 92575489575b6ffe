"""Who is on the other end of a Unix socket, as the kernel recorded it when
the peer connected: uid, primary gid and pid from SO_PEERCRED, supplementary
groups from SO_PEERGROUPS (Linux 4.13+).

Both options read the credentials the kernel stored at connect() time, so a
peer cannot change them afterwards and a recycled pid proves nothing: the
groups are never looked up in /proc/<pid>/status (a reused pid would lend
another process's groups) nor in the group database (which says what a user
would get at a login now, not what the peer has).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import socket
import struct
from dataclasses import dataclass, field

# <asm-generic/socket.h>; Python's socket module does not name it.
SO_PEERGROUPS = getattr(socket, "SO_PEERGROUPS", 59)
NGROUPS_MAX = 65536  # <linux/limits.h>
_PEERCRED = struct.Struct("3i")
# CPython's getsockopt takes at most 1024 bytes: 256 gid_t. Larger lists go
# through libc directly.
_PY_BUFLEN = 1024


@dataclass(frozen=True)
class PeerCredentials:
    """The peer's pid, uid, primary gid and every group it is in (the
    primary gid included)."""

    pid: int
    uid: int
    gid: int
    groups: frozenset[int] = field(default_factory=frozenset)


def _groups_via_libc(fd: int) -> list[int]:
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    buf = (ctypes.c_uint32 * NGROUPS_MAX)()
    n = ctypes.c_uint32(ctypes.sizeof(buf))
    if libc.getsockopt(fd, socket.SOL_SOCKET, SO_PEERGROUPS, buf, ctypes.byref(n)) != 0:
        e = ctypes.get_errno()
        raise OSError(e, f"SO_PEERGROUPS: {errno.errorcode.get(e, e)}")
    return list(buf[: n.value // 4])


def peer_groups(sock: socket.socket) -> list[int]:
    """The peer's supplementary groups (SO_PEERGROUPS)."""
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, SO_PEERGROUPS, _PY_BUFLEN)
    except OSError as exc:
        if exc.errno != errno.ERANGE:
            raise
        return _groups_via_libc(sock.fileno())
    return list(struct.unpack(f"{len(raw) // 4}I", raw[: len(raw) // 4 * 4]))


def peer_credentials(sock: socket.socket) -> PeerCredentials:
    """SO_PEERCRED and SO_PEERGROUPS of a connected Unix socket. A kernel
    without SO_PEERGROUPS (ENOPROTOOPT) yields the primary gid only: fewer
    rights, never more."""
    raw = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _PEERCRED.size)
    pid, uid, gid = _PEERCRED.unpack(raw)
    groups = {gid}
    try:
        groups.update(peer_groups(sock))
    except OSError as exc:
        if exc.errno != errno.ENOPROTOOPT:
            raise
    return PeerCredentials(pid, uid, gid, frozenset(groups))


__all__ = ["NGROUPS_MAX", "SO_PEERGROUPS", "PeerCredentials", "peer_credentials",
           "peer_groups"]
