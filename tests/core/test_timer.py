"""The absolute-deadline timer: no drift, overrun counting, statistics, and
the GIL released while it sleeps. Bounds are loose: this is behaviour, not a
benchmark (bench/ measures jitter)."""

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


def test_spin_wakes_at_the_deadline_never_before_and_spins_on_the_cpu():
    period, spin = 2e-3, 0.5e-3
    t = slipd.RateTimer(period, spin)
    assert t.spin_s == pytest.approx(spin)
    t0 = slipd.RateTimer.now_ns()
    t.start()
    cpu0 = time.thread_time()
    wakes = []
    for _ in range(50):
        t.wait()
        wakes.append(slipd.RateTimer.now_ns())
    cpu = time.thread_time() - cpu0
    # deadline k is at least t0 + (k + 1) periods: the spin never returns early
    assert all(w >= t0 + (k + 1) * period * 1e9 for k, w in enumerate(wakes))
    # the last 0.5 ms of each period is spent on the CPU, not asleep (loose:
    # a busy machine may wake the thread late and shorten the spin)
    assert cpu > 50 * 0.2e-3
    assert t.stats().latency_p50_us < 200


@pytest.mark.parametrize("spin", [-1e-6, 1e-3, float("nan")])
def test_bad_spin_is_refused(spin):
    with pytest.raises(ValueError, match="spin_s must be in"):
        slipd.RateTimer(1e-3, spin)
