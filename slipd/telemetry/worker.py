"""The recording worker: runs recording jobs one at a time on a thread of its
own, so that neither the loop nor housekeeping (event logging, checkpoints)
waits for one. A job hands the encoding (seconds of CPU for a 30 s ring
buffer in the pure-Python ``mcap`` writer) to a child process
(slipd.telemetry.dump_writer) and waits for it without holding the GIL.

Bounded: one job runs and at most ``max_waiting`` wait behind it (each holds
a copy of the ring); a job submitted beyond that is refused
(:class:`WorkerBusy`, one line), never queued without limit.

In lockstep (``inline=True``) a job runs in the caller's thread when
submitted, so a test reads the file as soon as housekeeping returns and
nothing runs between steps."""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable

log = logging.getLogger("slipd.telemetry")

Job = Callable[[], None]
MAX_WAITING = 2


class WorkerBusy(RuntimeError):
    """A job refused: one is being written and ``max_waiting`` wait."""


class RecordingWorker:
    def __init__(self, inline: bool = False, name: str = "slipd-recordings",
                 max_waiting: int = MAX_WAITING) -> None:
        self.inline = inline
        self.max_waiting = max_waiting
        self._q: queue.Queue[Job | None] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._name = name

    def submit(self, job: Job) -> None:
        if self.inline:
            self._run(job)
            return
        # Jobs submitted and not finished: the one being written and those
        # waiting (submit is called from housekeeping only).
        busy = self._q.unfinished_tasks
        if busy > self.max_waiting:
            raise WorkerBusy(f"{busy} recordings are being written or waiting "
                             f"(at most 1 + {self.max_waiting})")
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name=self._name, daemon=True)
            self._thread.start()
        self._q.put(job)

    @staticmethod
    def _run(job: Job) -> None:
        try:
            job()
        except Exception:  # noqa: BLE001 - a failed recording must not end the worker
            log.exception("writing a recording failed")

    def _serve(self) -> None:
        while True:
            job = self._q.get()
            try:
                if job is None:
                    return
                self._run(job)
            finally:
                self._q.task_done()

    def flush(self) -> None:
        """Wait until every job submitted so far is done."""
        if self._thread is not None:
            self._q.join()

    def close(self, timeout_s: float = 60.0) -> None:
        """Finish the queued recordings (a fault's dump at shutdown is kept),
        then end the thread."""
        if self._thread is None:
            return
        self._q.put(None)
        self._thread.join(timeout_s)
        self._thread = None

    @property
    def native_id(self) -> int | None:
        t = self._thread
        return t.native_id if t is not None and t.is_alive() else None


__all__ = ["MAX_WAITING", "RecordingWorker", "WorkerBusy"]
