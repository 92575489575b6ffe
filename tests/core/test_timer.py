"""The absolute-deadline timer: no drift, overrun counting, statistics, and
the GIL released while it sleeps. Bounds are loose: this is behaviour, not a
benchmark (bench/ measures jitter)."""

import contextlib
import os
import threading
import time

import pytest

import slipd


def test_period_holds_without_drift():
    t = slipd.RateTimer(2e-3)
    t.start()
    t0 = time.monotonic()
    n = 150
    for _ in range(n):
        t.wait()
    elapsed = time.monotonic() - t0
    # Absolute deadlines: total time is n periods, whatever each sleep's error.
    assert elapsed == pytest.approx(n * 2e-3, rel=0.25)
    s = t.stats()
    assert s.cycles == n
    assert s.period_jitter_p50_us <= s.period_jitter_p99_us <= s.period_jitter_max_us + 1
    assert s.latency_max_us >= 0


def test_overruns_are_counted_and_missed_periods_skipped():
    # 50 ms periods: on a loaded machine this thread can wait several
    # milliseconds for a CPU between two calls, which must not count as the
    # re-anchored deadline being missed.
    t = slipd.RateTimer(50e-3)
    t.start()
    t.wait()
    time.sleep(0.505)         # the work took ten periods
    assert t.wait() is False  # deadline already past
    s = t.stats()
    assert s.overruns == 1 and s.consecutive_overruns == 1
    assert s.skipped_periods >= 9
    assert t.wait() is True   # re-anchored: the next deadline is in the future
    assert t.stats().consecutive_overruns == 0
    t.reset_stats()
    assert t.stats().cycles == 0 and t.stats().overruns == 0


@pytest.mark.parametrize(("period", "spin_s"), [(5e-3, 0.0), (2e-3, 1.9e-3)],
                         ids=["sleep", "spin"])  # spin: nearly the whole period spun
def test_wait_releases_the_gil(period, spin_s):
    counter = [0]
    stop = threading.Event()

    def count():
        while not stop.is_set():
            counter[0] += 1

    th = threading.Thread(target=count)
    th.start()
    t = slipd.RateTimer(period, spin_s)
    t.start()
    before = counter[0]
    for _ in range(20):
        t.wait()
    stop.set()
    th.join()
    assert counter[0] - before > 1000


@pytest.mark.parametrize("period", [0.0, -1.0, float("nan"), 100.0])
def test_bad_period_is_refused(period):
    with pytest.raises(ValueError, match="period_s"):
        slipd.RateTimer(period)


@contextlib.contextmanager
def fifo_if_allowed():
    """SCHED_FIFO for this thread while inside, where the process may take it
    (root, or an RLIMIT_RTPRIO): a thread that wakes and spins ahead of every
    other process, as the daemon's loop thread does. Yields whether it got it."""
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except (OSError, AttributeError):
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, before[0], before[1])


def _timed_waits(period_s: float, spin_s: float, n: int) -> tuple[int, list[int], float]:
    """(start time [ns], wake times [ns], CPU time of this thread [s]) of n waits."""
    t = slipd.RateTimer(period_s, spin_s)
    assert t.spin_s == pytest.approx(spin_s)
    t0 = slipd.RateTimer.now_ns()
    t.start()
    cpu0 = time.thread_time()
    wakes = []
    for _ in range(n):
        t.wait()
        wakes.append(slipd.RateTimer.now_ns())
    return t0, wakes, time.thread_time() - cpu0


def test_spin_wakes_at_the_deadline_never_before_and_spins_on_the_cpu():
    """The spin never returns before the deadline, and it is spent on the
    CPU. On a loaded machine a thread of the normal class is preempted in
    its spin (4 burners on 2 cores once left 9.7 ms of CPU for 25 ms of
    spin), so the test takes SCHED_FIFO where it may, as the daemon's loop
    does; where it may not, the spinning timer is compared with a sleeping
    one measured in the same run, under the same load."""
    period, spin, n = 2e-3, 0.5e-3, 50
    with fifo_if_allowed() as fifo:
        t0, wakes, cpu = _timed_waits(period, spin, n)
        _, _, cpu_sleep = _timed_waits(period, 0.0, n)
    # deadline k is at least t0 + (k + 1) periods: the spin never returns early
    assert all(w >= t0 + (k + 1) * period * 1e9 for k, w in enumerate(wakes))
    if fifo:  # the last 0.5 ms of each period spent on the CPU, not asleep
        assert cpu > n * 0.3e-3, (cpu, cpu_sleep)
    # a sleeping wait costs microseconds of CPU; a spinning one most of spin_s
    assert cpu > 4 * cpu_sleep, (cpu, cpu_sleep)


@pytest.mark.parametrize("spin", [-1e-6, 1e-3, float("nan")])
def test_bad_spin_is_refused(spin):
    with pytest.raises(ValueError, match="spin_s must be in"):
        slipd.RateTimer(1e-3, spin)
