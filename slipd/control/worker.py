"""Slow control requests (planning, weight files, writing a recording) run
here, on one thread of their own, so the server thread that answers stops
never waits for them.

Each job has a deadline. Past it the server answers "timeout" at once and
the job's late result is thrown away; a job that would change something
first calls :meth:`Job.commit`, which fails once the server has answered, so
a request reported as timed out never takes effect afterwards. One job runs
at a time and at most ``max_queued`` wait: a client cannot stack up work.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from typing import Any

QUEUED, RUNNING, COMMITTED, DONE, TIMED_OUT = "queued", "running", "committed", "done", \
    "timed_out"


class Job:
    """One slow request: who asked (``owner``, the server's connection key),
    what (``payload``), until when (``deadline_s``, monotonic)."""

    __slots__ = ("owner", "payload", "deadline_s", "state", "reply", "_lock")

    def __init__(self, owner: Any, payload: Any, deadline_s: float) -> None:
        self.owner = owner
        self.payload = payload
        self.deadline_s = deadline_s
        self.state = QUEUED
        self.reply: Any = None
        self._lock = threading.Lock()

    def commit(self) -> bool:
        """Called by the work just before it takes effect: True if it may
        (the server has not answered timeout), and from then on it will not."""
        with self._lock:
            if self.state == RUNNING:
                self.state = COMMITTED
            return self.state == COMMITTED

    def expire(self) -> bool:
        """Called by the server at the deadline: True if the job is abandoned
        now (it had not committed nor finished)."""
        with self._lock:
            if self.state in (QUEUED, RUNNING):
                self.state = TIMED_OUT
                return True
            return False

    def _begin(self) -> bool:
        with self._lock:
            if self.state != QUEUED:
                return False
            self.state = RUNNING
            return True

    def _finish(self, reply: Any) -> bool:
        with self._lock:
            if self.state not in (RUNNING, COMMITTED):
                return False
            self.state = DONE
            self.reply = reply
            return True


class SlowWorker:
    """Runs ``run(job) -> reply`` for each submitted job on one thread; puts
    finished jobs on ``done`` and calls ``wake()`` (the server's wake-up)."""

    def __init__(self, run: Callable[[Job], Any], wake: Callable[[], None],
                 max_queued: int = 2, clock: Callable[[], float] = time.monotonic) -> None:
        self._run = run
        self._wake = wake
        self.max_queued = max_queued
        self._clock = clock
        self._queue: collections.deque[Job] = collections.deque()
        self.done: collections.deque[Job] = collections.deque()
        self._cv = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._serve, name="slipd-control-slow",
                                        daemon=True)
        self.busy_s_max = 0.0

    def start(self) -> SlowWorker:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def submit(self, job: Job) -> bool:
        """Queue ``job``; False (nothing queued) when the queue is full."""
        with self._cv:
            if len(self._queue) >= self.max_queued:
                return False
            self._queue.append(job)
            self._cv.notify()
            return True

    def _serve(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                job = self._queue.popleft()
            if not job._begin():  # abandoned while it waited
                continue
            t0 = self._clock()
            reply = self._run(job)
            self.busy_s_max = max(self.busy_s_max, self._clock() - t0)
            if job._finish(reply):
                self.done.append(job)
                self._wake()


__all__ = ["Job", "SlowWorker"]
