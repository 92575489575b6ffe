"""Error hierarchy shared by the device codecs.

Every decoding failure raises a subclass of :class:`FrameError` (itself a
``ValueError``) carrying a stable numeric ``code`` and a one-line message.
Codecs never guess: a frame that does not match its documented layout is
refused, never patched up.

| code | class                 | meaning                                              |
|------|-----------------------|------------------------------------------------------|
| 10   | FrameLengthError      | payload length does not match the message layout     |
| 11   | UnknownCommandError   | CAN command id not part of the supported set         |
| 12   | ArbitrationIdError    | 29-bit id, or 11-bit id outside 0..0x7FF             |
| 13   | NodeIdError           | node id outside 0..63                                |
| 14   | NonFiniteError        | NaN or infinite float field                          |
| 15   | ValueRangeError       | integer/enum field out of range, float beyond f32    |
| 16   | RemoteFrameError      | RTR frame where none is allowed, or RTR with data    |
| 20   | WitSyncError          | WIT packet does not start with 0x55                  |
| 21   | WitChecksumError      | WIT checksum mismatch                                |
| 22   | WitUnknownTypeError   | WIT packet type this codec does not decode           |
"""

from __future__ import annotations


class FrameError(ValueError):
    """A frame or packet could not be encoded/decoded. ``code`` is stable."""

    code: int = 1

    def __init__(self, message: str) -> None:
        # One line, always: log lines and CLI errors stay greppable.
        super().__init__(" ".join(str(message).split()))

    def __reduce__(self) -> tuple[type, tuple[str]]:
        return (type(self), (str(self),))


class FrameLengthError(FrameError):
    code = 10


class UnknownCommandError(FrameError):
    code = 11


class ArbitrationIdError(FrameError):
    code = 12


class NodeIdError(FrameError):
    code = 13


class NonFiniteError(FrameError):
    code = 14


class ValueRangeError(FrameError):
    code = 15


class RemoteFrameError(FrameError):
    code = 16


class WitSyncError(FrameError):
    code = 20


class WitChecksumError(FrameError):
    code = 21


class WitUnknownTypeError(FrameError):
    code = 22


__all__ = [
    "ArbitrationIdError",
    "FrameError",
    "FrameLengthError",
    "NodeIdError",
    "NonFiniteError",
    "RemoteFrameError",
    "UnknownCommandError",
    "ValueRangeError",
    "WitChecksumError",
    "WitSyncError",
    "WitUnknownTypeError",
]
