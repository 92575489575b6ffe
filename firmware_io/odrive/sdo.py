"""Reading and writing ODrive parameters over CAN Simple (RxSdo / TxSdo).

:class:`SdoSession` wraps one :class:`~firmware_io.odrive.client.ODriveAxis`
and an :class:`~firmware_io.odrive.endpoints.EndpointTable`. Before any
parameter access it asks the drive for Get_Version and refuses a table made
for another firmware (ids differ between versions). Reads wait for the
TxSdo naming the endpoint; writes are verified by reading back (the
drive's answer to a write is not relied on).

Waiting never sleeps on its own: between checks it calls ``pump()``, which
moves the world on: in a lockstep rig it advances the simulated clock and
the virtual drives one step, in a command-line tool on a real bus it polls
the bus and sleeps a millisecond. Timeouts are measured on the session's
``clock`` (the rig's simulated clock, or CLOCK_MONOTONIC), so a lockstep
test gives the same answer on any machine.

Every failure is an :class:`SdoError` with a one-line message naming the
node and the endpoint: no answer, an answer this endpoint's type cannot
carry, a read-back that differs, a different firmware.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from typing import Any

from firmware_io.clock import Clock
from firmware_io.odrive.client import DriveSendError, ODriveAxis
from firmware_io.odrive.codec import Version
from firmware_io.odrive.endpoints import Endpoint, EndpointError, EndpointTable

DEFAULT_TIMEOUT_S = 0.1  # per attempt; a drive answers within a few ms


class SdoError(RuntimeError):
    """A parameter access failed (one-line message)."""


class SdoTimeout(SdoError):
    """The drive did not answer."""


def _sleep_pump() -> None:
    time.sleep(0.001)


def same_value(endpoint: Endpoint, a: Any, b: Any) -> bool:
    """Equal as the drive stores them (a float compared as float32)."""
    if endpoint.type == "float":
        fa = struct.unpack("<f", struct.pack("<f", float(a)))[0]
        fb = struct.unpack("<f", struct.pack("<f", float(b)))[0]
        return fa == fb or (math.isinf(fa) and fa == fb)
    return a == b


class SdoSession:
    """Parameter access to one drive."""

    def __init__(self, axis: ODriveAxis, table: EndpointTable, *,
                 pump: Callable[[], None] = _sleep_pump, clock: Clock | None = None,
                 timeout_s: float = DEFAULT_TIMEOUT_S, attempts: int = 2) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        if attempts < 1:
            raise ValueError(f"attempts must be >= 1, got {attempts!r}")
        self.axis = axis
        self.table = table
        self._pump = pump
        self._clock = clock if clock is not None else axis._clock
        self.timeout_s = float(timeout_s)
        self.attempts = int(attempts)
        self.version: Version | None = None

    @property
    def node_id(self) -> int:
        return self.axis.node_id

    def _wait(self, done: Callable[[], bool]) -> bool:
        deadline = self._clock() + self.timeout_s
        while True:
            if done():
                return True
            if self._clock() >= deadline:
                return False
            self._pump()

    def request_version(self) -> Version:
        """Get_Version (RTR), waited for; does not check it."""
        for _ in range(self.attempts):
            _, before = self.axis.latest("version")
            try:
                self.axis.request_version()
            except DriveSendError as exc:
                raise SdoError(str(exc)) from None

            def answered(before: float | None = before) -> bool:
                _, at = self.axis.latest("version")
                return at is not None and (before is None or at > before)

            if self._wait(answered):
                frame, _ = self.axis.latest("version")
                assert isinstance(frame, Version)
                self.version = frame
                return frame
        raise SdoTimeout(f"node {self.node_id}: no answer to Get_Version within "
                         f"{self.attempts} x {self.timeout_s:g} s")

    def check_version(self) -> Version:
        """Get_Version, and refuse a table made for another firmware or board."""
        version = self.request_version()
        try:
            self.table.check_firmware(version.firmware, version.hardware)
        except EndpointError as exc:
            raise SdoError(f"node {self.node_id}: {exc}") from None
        return version

    def _require_version(self) -> None:
        if self.version is None:
            self.check_version()

    def _endpoint(self, path: str) -> Endpoint:
        try:
            endpoint = self.table[path]
        except EndpointError as exc:
            raise SdoError(f"node {self.node_id}: {exc}") from None
        if not endpoint.sdo_capable:
            raise SdoError(f"node {self.node_id}: {path} is a {endpoint.type}, not carried "
                           "by a CAN Simple SDO")
        return endpoint

    def read(self, path: str) -> Any:
        """The endpoint's value, in its type."""
        self._require_version()
        endpoint = self._endpoint(path)
        if endpoint.is_function:
            raise SdoError(f"node {self.node_id}: {path} is a function: call it, not read it")
        for _ in range(self.attempts):
            try:
                seq = self.axis.sdo_read_request(endpoint)
            except DriveSendError as exc:
                raise SdoError(str(exc)) from None

            def answered(seq: int = seq) -> bool:
                answer = self.axis.sdo_answer(endpoint.id)
                return answer is not None and answer[2] > seq

            if self._wait(answered):
                answer = self.axis.sdo_answer(endpoint.id)
                assert answer is not None
                try:
                    return endpoint.decode(answer[0])
                except EndpointError as exc:
                    raise SdoError(f"node {self.node_id}: {exc}") from None
        raise SdoTimeout(f"node {self.node_id}: no answer to the read of {path} (endpoint "
                         f"{endpoint.id}) within {self.attempts} x {self.timeout_s:g} s")

    def write(self, path: str, value: Any, *, verify: bool = True) -> None:
        """Write, then (``verify``) read back and compare."""
        self._require_version()
        endpoint = self._endpoint(path)
        if endpoint.is_function:
            raise SdoError(f"node {self.node_id}: {path} is a function: call it")
        try:
            endpoint.encode(value)  # refuse a bad value before anything is sent
            self.axis.sdo_write(endpoint, value)
        except EndpointError as exc:
            raise SdoError(f"node {self.node_id}: {exc}") from None
        except DriveSendError as exc:
            raise SdoError(str(exc)) from None
        if verify:
            got = self.read(path)
            if not same_value(endpoint, got, value):
                raise SdoError(f"node {self.node_id}: wrote {path} = {value!r}, it reads back "
                               f"{got!r} (refused by the drive?)")

    def call(self, path: str) -> None:
        """Call a function endpoint (no arguments)."""
        self._require_version()
        endpoint = self._endpoint(path)
        try:
            self.axis.sdo_call(endpoint)
        except ValueError as exc:
            raise SdoError(f"node {self.node_id}: {exc}") from None
        except DriveSendError as exc:
            raise SdoError(str(exc)) from None

    def settle(self, seconds: float) -> None:
        """Let ``seconds`` pass on the session's clock (pumping), e.g. for a
        reboot to finish."""
        deadline = self._clock() + seconds
        self._wait(lambda: self._clock() >= deadline)


__all__ = ["DEFAULT_TIMEOUT_S", "SdoError", "SdoSession", "SdoTimeout", "same_value"]
