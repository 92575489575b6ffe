"""``slipd drives``' checks, run by the daemon before it arms.

The loop thread owns the bus, so nothing here waits for an answer: when the
supervisor opens, :meth:`ArmCheck.request` asks each ODrive for Get_Version
and reads the endpoints ``slipd drives`` checks over SDO (22 frames and as
many answers for two drives); the loop receives the answers with the rest of
the drive's frames. When a start is asked, :meth:`ArmCheck.problem` reads
what arrived: no watchdog answer yet, another firmware or board, or a
disabled watchdog is a reason not to arm (one line, naming the node and what
to do); every other wrong finding is a warning, given once. The supervisor
asks again after every check (of all drives), so the next one reads fresh
answers.
"""

from __future__ import annotations

from firmware_io.odrive.client import DriveSendError, ODriveAxis
from firmware_io.odrive.endpoints import EndpointError, EndpointTable
from slipd.config import Config
from slipd.drive_checks import ARM_PATHS, CHECKED_PATHS, arm_findings, format_value


class ArmCheck:
    def __init__(self, cfg: Config, table: EndpointTable) -> None:
        self.cfg = cfg
        self.table = table
        self.paths = tuple(p for p in CHECKED_PATHS if p in table)
        self._warned: set[str] = set()

    def request(self, axis: ODriveAxis) -> None:
        """Ask (do not wait): Get_Version and the watchdog endpoints."""
        try:
            axis.request_version()
            for path in self.paths:
                axis.sdo_read_request(self.table[path])
        except DriveSendError:
            pass  # no answer follows: problem() says so and asks again

    def pending(self, axis: ODriveAxis) -> str | None:
        """Why the check cannot judge ``axis`` yet (an answer it needs has not
        arrived), or None once it can: what a caller polls before it arms."""
        n = axis.node_id
        version, _ = axis.latest("version")
        if version is None:
            return (f"node {n} has not answered Get_Version (needed to read its watchdog "
                    "over SDO); try again")
        try:
            self.table.check_firmware(version.firmware,  # type: ignore[union-attr]
                                      version.hardware)  # type: ignore[union-attr]
        except EndpointError:
            return None  # judged now: another firmware (its endpoints may never answer)
        for path in self.paths:
            endpoint = self.table[path]
            if path in ARM_PATHS and axis.sdo_answer(endpoint.id) is None:
                return (f"node {n} has not answered the read of {path} (endpoint "
                        f"{endpoint.id}); try again")
        return None

    def problem(self, axis: ODriveAxis) -> tuple[str | None, list[str]]:
        """``(why not to arm or None, warnings)`` from the answers received."""
        n = axis.node_id
        waiting = self.pending(axis)
        if waiting is not None:
            return waiting, []
        version, _ = axis.latest("version")
        try:
            self.table.check_firmware(version.firmware,  # type: ignore[union-attr]
                                      version.hardware)  # type: ignore[union-attr]
        except EndpointError as exc:
            return f"node {n}: {exc}", []
        values = {}
        for path in self.paths:
            endpoint = self.table[path]
            answer = axis.sdo_answer(endpoint.id)
            try:
                if answer is None:
                    continue  # not an arm path (pending() saw those): judged when answered
                values[path] = endpoint.decode(answer[0])
            except EndpointError as exc:
                if path in ARM_PATHS:
                    return f"node {n}: {exc}", []
        blockers, warnings = arm_findings(values, self.cfg)
        if blockers:
            f = blockers[0]
            return (f"node {n}: {f.path} = {format_value(f.value)} (want {f.want}): "
                    f"{f.why}; run `slipd drives --apply`"), []
        new = [f"node {n}: {f.path} = {format_value(f.value)} (want {f.want}): {f.why}"
               for f in warnings]
        new = [w for w in new if w not in self._warned]
        self._warned.update(new)
        return None, new


__all__ = ["ArmCheck"]
