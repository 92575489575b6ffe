"""Control-loop benchmark: the slipd daemon at 1 kHz against the virtual robot.

Usage::

    .venv/bin/python bench/loop.py [--seconds 60] [--rate 1000] [--json FILE]
                                   [--realtime-priority 0] [--cpu N]
                                   [--spin-us 50] [--no-governor]
                                   [--drives odrive|cia402|both]

What runs, in one run:

* the daemon (``slipd.supervisor.Supervisor``: the control loop, which also
  drains the CAN bus and reads the IMU's port, the IMU's reconnect thread,
  housekeeping) driving the virtual robot around a circle at
  0.5 m/s for ``--seconds`` (60 s by default; shorter for a quick check),
  with the traction estimator and the reference governor in the loop as
  configured by default (``--no-governor``: governor off, mu_hat still
  estimated);
* the virtual robot in a *separate process* (``slipd virtual-robot`` on
  python-can ``udp_multicast``) when a private loopback-only network
  namespace can be made (``unshare -n``; the whole benchmark then re-runs
  itself inside one), otherwise in this process on the ``virtual`` bus (the
  robot's physics then competes with the daemon for the GIL, and the report
  says so);
* beside it, for the same duration and at the same rate, a plain Python
  loop in its own process: ``time.sleep(next_deadline - now)``, the way a
  daemon without an absolute-deadline timer would be written;
* after it, the HIL transport's floor (robot in its own process only): two
  torque datagrams a period through the core's ``FrameIo`` (one sendmmsg) to
  an echo process that answers every second one, and the drain of the
  answers; its CPU is what udp_multicast costs the kernel, which a daemon
  cannot avoid on this transport (``cpu_share_transport_floor``);
* after it, the machine's floor: the bare core ``RateTimer`` doing no work,
  in its own process, at the same rate, spin, scheduling and CPU and for the
  same duration, under the background the daemon had (the robot still
  stepping its plant, the sleep loop beside it): ``*_bare_timer``; then once
  more alone (``details.bare_timer_alone``), so a run takes three times
  ``--seconds``. On a virtual CPU the
  host's preemption sets that floor; the daemon's figures are stated as
  ratios to it.

The virtual drives send encoder estimates every 2 ms (``--encoder-period-s``;
an ODrive's ``encoder_msg_rate_ms``, 10 ms by default): 1000 frames/s for the
two drives instead of 2000. Tracking against the in-process virtual robot is
the same either way (max / RMS error against the reference, 1 ms vs 2 ms:
floor-a 2 m line 4.5 / 2.4 vs 5.5 / 2.7 mm, floor-c 1 m line 3.8 / 1.5 vs
3.9 / 1.7 mm, ice-patch 3 m line 99 / 26 vs 99 / 22 mm, floor-b half circle
3.9 / 2.0 vs 3.6 / 2.0 mm), while each
received frame costs the daemon's loop ~35 us to drain.

Reported: period jitter p50 / p99 / max [us] (|actual period - nominal|),
deadline-miss rate (cycles that started after their deadline, from the
core RateTimer's overrun count; for the sleep loop, periods longer than 1.5
nominal periods... measured the same way: a wake-up after the next deadline),
and the daemon's CPU share of one core (its threads' utime + stime over wall
time, from /proc). ``--json FILE`` writes ``{"p99_jitter_us", "miss_rate",
"cpu_share", "p99_jitter_us_sleep_loop", "p99_jitter_us_bare_timer",
"miss_rate_bare_timer", "cpu_share_bare_timer", "p99_jitter_over_bare_timer",
"miss_rate_over_bare_timer"}`` (the ratios daemon / bare timer; null when the
bare timer missed none and the daemon did) plus the details.

``--telemetry-ab S`` adds, on the same daemon after the main measurement,
four phases of S seconds: telemetry off, on, off, on (on: the Foxglove live
view at decimation 10 with a client in another process subscribed to every
channel, and the Prometheus endpoint scraped once a second), and reports the
loop thread's CPU share off and on (``telemetry_ab`` in the JSON; the
target: on adds < 2 % of a core). Measured (``--seconds 10 --telemetry-ab
15``, load average ~3 on the 2 cores from other work): loop thread 18.9 /
21.4 % off, 20.3 / 21.0 % on, +0.47 % of a core; the live thread itself
7.7-8.0 % and the process +12.8 % (the SDK's threads, the scrapes); misses
0.11 / 0.54 % off, 1.41 / 0.85 % on. A second run (``--telemetry-ab 20``):
19.7 / 20.2 % off, 20.3 / 22.1 % on, +1.25 % of a core; live thread
6.8-8.2 %, process +12.6 %; misses 0.10 / 0.20 % off, 0.27 / 1.38 % on.
Before the live thread yielded the GIL
after each message the loop missed 4.2-4.4 % of its deadlines with it on.

``--phase-s S`` (15 by default; 0 skips them) adds, on the same daemon after
that, the conditions of the control loop's real-time targets, each measured
on the loop's own timer and stated against the daemon's plain figures and
the bare timer's of the same run (each phase drives, reset and started again
if an earlier one faulted; a phase that faults the daemon says so in its
row, ``fault``; ``ratios``: targets <= 1.2x the daemon's
``miss_rate`` and <= 1.5x ``miss_rate_bare_timer``, p99 jitter with the GIL
hog <= 1.5x the bare timer's):

* ``miss_rate_dump``: from asking for a fault dump of the whole ring
  (``telemetry.recorder_s``, 30 s) until the file is in place, written by the
  child writer (slipd.telemetry.dump_writer); ``miss_rate_dump_in_thread``:
  the same dump written by the recording worker thread in the daemon's
  process, as slipd did before (the comparison, same run; last, as it can
  starve the loop into a fault);
* ``miss_rate_telemetry``: S seconds with the live view's every channel
  subscribed by a client in another process and the metrics scraped at 5 Hz;
* ``miss_rate_gil_hog``, ``p99_jitter_us_gil_hog``: S seconds with a thread
  of the daemon's process holding the GIL in one C call for 50 ms every
  100 ms and running a pure-Python busy loop between: the Python loop's
  limit (every other period of it waits on the GIL);
* ``cycle_us``: the whole period, wake-up to the torques sent, mean over the
  main measurement.

After the daemon closed, with the robot still running and the sleep loop
beside it again, ``slipd_core.RtLoop`` in its own C++ thread on the same
configuration, robot and bus (bench/rt_thread.py; robot in its own process
only: the in-process virtual bus has no socket for the core's ``FrameIo``,
the keys are then null): frames drained and torques sent by ``FrameIo`` on
the udp_multicast sockets, the IMU's pty read by the loop thread, no Python
in the period; a Python thread beats, reads the ring and the events every
20 ms (its CPU reported apart: outside the period). ``rt_miss_rate``
(``--seconds`` driving a 1 m circle by velocity command),
``rt_miss_rate_gil_hog`` and ``rt_p99_jitter_us_gil_hog`` (``--phase-s``
with the same GIL hog in this process, bench/gil_hog.py), ``rt_cpu_share``
(the loop thread), ``rt_cycle_us`` (drain to torques sent, mean); ratios:
each miss rate over RtLoop's plain one (target <= 1.2x) and the bare
timer's (<= 1.5x), the hog's p99 jitter over the bare timer's (<= 1.5x),
``rt_cpu_share`` above the bare timer's plus the transport floor (target
<= +0.02). ``--no-rt-thread`` skips it.

Measured (``--seconds 40 --phase-s 15``, robot in its own process, 2-core
host shared with other work), two runs: plain misses 0.118 / 0.483 %, bare
timer 0.057 / 0.040 %; ``miss_rate_dump`` 0.192 / 0.460 % (1.63x / 0.95x
plain; the dump took 9.4 / 28.0 s) against ``miss_rate_dump_in_thread``
16.1 / 3.29 % (137x / 6.8x; 10.1 / 14.3 s, max period 31 / 50 ms);
``miss_rate_telemetry`` 0.574 / 1.275 % (4.9x / 2.6x); ``miss_rate_gil_hog``
27.1 / 5.9 % with ``p99_jitter_us_gil_hog`` at the timer histogram's ceiling
(20 ms; max 54 / 52 ms): the Python loop cannot hold its period against its
own process's GIL; ``cycle_us`` 117 / 131 us.

``--drives cia402``: the virtual robot's drives are two virtual CiA 402
nodes (1 and 2, one axis each; TPDOs on every SYNC) and the daemon speaks
CANopen through the core's ``Cia402Link``; ``--drives both`` runs the whole
benchmark with ODrives, then with CiA 402 nodes, and reports ``cycle_us``
and ``cpu_share`` of each and their ratios (``--json``: ``{"odrive": ...,
"cia402": ..., "cia402_over_odrive": {...}}``). Measured (``--drives both
--seconds 10 --phase-s 0``, robot in its own process, 2-core host at load
average 8-9 from other work), two runs: ``cycle_us`` CiA 402 343 / 327 us
against ODrive 123 / 105 us (2.8x / 3.1x), loop thread CPU 38.2 / 37.5 %
against 16.1 / 14.8 % (2.4x / 2.5x), misses 1.06 / 0.10 % against 0.24 /
0.30 %; the first CiA 402 run faulted (TRACKING_ERROR, pose error 0.5 m),
the second did not. The CiA 402 period still runs the 402 state machine,
the drives' fault judgement (each value a ``raw()`` dict from the link)
and the SYNC through python-can's send, in Python.

Targets on a 2-core machine: miss rate < 0.1 %, p99 jitter at least 3x better
than the sleep loop, CPU share < 25 % of one core. Read the figures against
the bare timer's of the same run: the host's preemption moves both, and the
ratio is what the daemon adds to the machine's floor.

Last full runs (60 s each, one after the other, loop spin 50 us, the loop
reading the CAN bus and the IMU's port itself): governor on (default), two
runs: jitter p50 / p99 / max 1 / 2 / 2891 and 1 / 2 / 11939 us, misses
0.022 and 0.030 %, CPU 20.5 and 19.8 % (all of it the loop thread; the IMU
thread only reconnects), sleep loop p99 163 and 114 us; governor off:
1 / 1 / 2173 us, 0.007 %, 20.3 %, sleep loop p99 65 us. The spin's share:
spin 0 (30 s) 17.1 % CPU at p99 17 us against the sleep loop's 51 us (a
quiet moment: the sleep loop's p99 is then its 50 us timer slack). Host
noise moves these by several points: with an IMU reader thread still in
place, five 60 s runs gave 21.7-24.9 %. Before this round (encoder
estimates at 500 Hz already): 28.8 % (loop thread 17.8 %, CAN receive
thread 8.6 %, IMU reader 2.4 %), p99 20 us.

Where a cycle's CPU goes now (thread CPU time per section, us per cycle):
draining the bus 45-55 (1.2 frames and the empty read that ends it), the
two torque sends 39-44 (most of it the kernel delivering the multicast
datagram and waking the robot process inside sendto), reading and checking
feedback 20-24, the flight recorder row 15-17, controller step and limiter
10-12, governor 7-8, estimator 7-9, traction estimator 4-5 (the last three
one call each into the C++ core), the spin ~45. A receive thread cost ~80 us
per frame (wake-up and two GIL hand-offs) where draining costs ~35 us; the
IMU reader thread cost 1.4-2.1 % of a core for 200 bursts a second.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

GROUP = "239.74.163.2"
FIX_PORT = 47811
_SLEEP_LOOP = r"""
import json, sys, time
period = 1.0 / float(sys.argv[1]); seconds = float(sys.argv[2])
n = int(seconds / period)
wakes = []
t0 = time.monotonic(); deadline = t0 + period
for _ in range(n):
    delay = deadline - time.monotonic()
    if delay > 0:
        time.sleep(delay)
    wakes.append(time.monotonic())
    deadline += period
    x = 0.0
    for i in range(200):  # a token of work, like reading and sending
        x += i
jit = sorted(abs((b - a) - period) * 1e6 for a, b in zip(wakes, wakes[1:]))
late = sum(1 for i, w in enumerate(wakes) if w > t0 + (i + 2) * period)
print(json.dumps({"p50": jit[len(jit) // 2], "p99": jit[int(0.99 * len(jit))], "max": jit[-1],
                  "miss_rate": late / len(wakes), "cycles": len(wakes)}))
"""


# The machine's floor: the core's RateTimer alone, doing nothing, at the same
# rate, spin and scheduling as the daemon's loop, in a process of its own.
_BARE_TIMER = r"""
import json, os, sys, time
from slipd_core import RateTimer
from slipd.loop import apply_realtime
rate, seconds, spin_us, prio = (float(a) for a in sys.argv[1:5])
cpus = [int(c) for c in sys.argv[5].split(",") if c]
denied = apply_realtime(int(prio), cpus, True)
timer = RateTimer(1.0 / rate, spin_us * 1e-6)
n = int(seconds * rate)
c0, w0 = time.thread_time(), time.monotonic()
timer.start()
for _ in range(n):
    timer.wait()
cpu, wall = time.thread_time() - c0, time.monotonic() - w0
st = timer.stats()
print(json.dumps({"p50": st.period_jitter_p50_us, "p99": st.period_jitter_p99_us,
                  "max": st.period_jitter_max_us, "miss_rate": st.overruns / max(1, st.cycles),
                  "overruns": int(st.overruns), "skipped_periods": int(st.skipped_periods),
                  "latency_p99_us": st.latency_p99_us, "latency_max_us": st.latency_max_us,
                  "cycles": int(st.cycles), "seconds": wall, "cpu_share": cpu / wall,
                  "realtime_denied": denied}))
"""


# The HIL transport's own cost: what the daemon's loop pays the kernel per
# period for its frames, with no daemon: the two torque datagrams (one
# sendmmsg) to a robot process that blocks in recv and answers every second
# one with an encoder frame, and the drain that takes the answers, at the
# same rate, through the same core FrameIo, in a process of its own.
_ECHO_ROBOT = r"""
import can, sys
from firmware_io.bus import open_bus
bus = open_bus("udp_multicast", sys.argv[1])
print("up", flush=True)
n = 0
while bus.recv(1.0) is not None:
    n += 1
    if n % 2 == 0:
        bus.send(can.Message(arbitration_id=0x09, is_extended_id=False, data=bytes(8)))
bus.shutdown()
"""
_TRANSPORT_FLOOR = r"""
import json, subprocess, sys, time
from firmware_io.bus import open_bus
from firmware_io.frame_batch import batch_io
from slipd_core import RateTimer
from slipd.loop import apply_realtime
rate, seconds, group, prio, echo_code = (float(sys.argv[1]), float(sys.argv[2]), sys.argv[3],
                                         int(sys.argv[4]), sys.argv[5])
echo = subprocess.Popen([sys.executable, "-c", echo_code, group], stdout=subprocess.PIPE,
                        text=True)
echo.stdout.readline()
bus = open_bus("udp_multicast", group)
io = batch_io(bus)
denied = apply_realtime(prio, [], True)
frames = ((0x0E, bytes(8)), (0x2E, bytes(8)))
n = int(seconds * rate)
timer = RateTimer(1.0 / rate, 0.0)
timer.start()
send_ns = drain_ns = got = 0
w0 = time.monotonic()
for _ in range(n):
    timer.wait()
    a = time.thread_time_ns()
    io.send(frames)
    b = time.thread_time_ns()
    got += len(io.drain(64))
    drain_ns += time.thread_time_ns() - b
    send_ns += b - a
wall = time.monotonic() - w0
echo.wait(5)
bus.shutdown()
print(json.dumps({"send_us": send_ns / n / 1e3, "drain_us": drain_ns / n / 1e3,
                  "frames_per_period": got / n, "cpu_share": (send_ns + drain_ns) * 1e-9 / wall,
                  "realtime_denied": denied}))
"""


# A Foxglove client and a Prometheus scraper, in a process of their own, for
# the telemetry A/B: subscribes to every live channel (the most the live view
# can cost: every topic encoded) and scrapes the metrics once a second.
_TELEMETRY_CLIENT = r"""
import json, sys, threading, time, urllib.request
from websockets.sync.client import connect
ws_url, metrics_url, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
scrape_period_s = float(sys.argv[4]) if len(sys.argv) > 4 else 1.0
counts = {"messages": 0, "bytes": 0, "scrapes": 0}
stop = threading.Event()
def scrape():
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    while not stop.wait(scrape_period_s):
        with opener.open(metrics_url, timeout=5) as r:
            r.read()
        counts["scrapes"] += 1
with connect(ws_url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
             proxy=None, max_size=None, close_timeout=0.5) as ws:
    chans = []
    while not chans:
        doc = json.loads(ws.recv(timeout=10))
        if doc.get("op") == "advertise":
            chans = doc["channels"]
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": c["id"]} for i, c in enumerate(chans)]}))
    t = threading.Thread(target=scrape, daemon=True)
    t.start()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            m = ws.recv(timeout=0.2)
        except TimeoutError:
            continue
        if isinstance(m, bytes):
            counts["messages"] += 1
            counts["bytes"] += len(m)
    stop.set()
print(json.dumps({**counts, "channels": len(chans)}))
"""


def _telemetry_ab(sup: Any, phase_s: float) -> dict[str, Any]:
    """The loop thread's CPU share with telemetry off and on, alternating
    off / on / off / on (``phase_s`` each) on the running daemon: on = the
    live view (decimation 10) with a client subscribed to every channel,
    and the metrics endpoint scraped once a second."""
    import foxglove  # noqa: F401 - imported (a native library) before measuring
    import prometheus_client  # noqa: F401

    from slipd.telemetry.live import LiveServer
    from slipd.telemetry.metrics_server import MetricsServer

    loop_tid = sup.loop._thread.native_id
    timer = sup.loop._timer
    phases: list[dict[str, Any]] = []
    for on in (False, True, False, True):
        live = metrics = client = None
        if on:
            live = LiveServer(sup, "127.0.0.1", 0, 10).start()
            metrics = MetricsServer(sup, "127.0.0.1", 0).start()
            client = subprocess.Popen([sys.executable, "-c", _TELEMETRY_CLIENT, live.url,
                                       metrics.url, repr(phase_s + 1.0)],
                                      stdout=subprocess.PIPE, text=True,
                                      cwd=Path(__file__).resolve().parent)
            time.sleep(1.0)  # connected and subscribed before measuring
        tids = [loop_tid] + [t.native_id for t in (getattr(live, "thread", None),
                                                   getattr(metrics, "thread", None))
                             if t is not None and t.native_id is not None]
        timer.reset_stats()
        e0, p0, w0 = _thread_cpu_each(tids), _process_cpu_s(), time.monotonic()
        time.sleep(phase_s)
        e1, p1, w1 = _thread_cpu_each(tids), _process_cpu_s(), time.monotonic()
        st = timer.stats()
        wall = w1 - w0
        row: dict[str, Any] = {
            "telemetry": on, "seconds": wall, "state": sup.state.value,
            "p99_jitter_us": st.period_jitter_p99_us, "max_jitter_us": st.period_jitter_max_us,
            "miss_rate": st.overruns / max(1, st.cycles),
            "loop_cpu_share": (e1[loop_tid][0] - e0[loop_tid][0]) / wall,
            "process_cpu_share": (p1 - p0) / wall}
        if live is not None:
            row["live_thread_cpu_share"] = (e1[live.thread.native_id][0]
                                            - e0[live.thread.native_id][0]) / wall
            row["live_rows_published"] = live.published
        if client is not None:
            out = client.communicate(timeout=phase_s + 30)[0]
            row["client"] = json.loads(out) if out.strip() else None
        for srv in (live, metrics):
            if srv is not None:
                srv.stop()
        phases.append(row)
    off = [p["loop_cpu_share"] for p in phases if not p["telemetry"]]
    on_ = [p["loop_cpu_share"] for p in phases if p["telemetry"]]
    return {"phase_s": phase_s, "phases": phases,
            "loop_cpu_share_off": sum(off) / len(off), "loop_cpu_share_on": sum(on_) / len(on_),
            "loop_cpu_share_added": sum(on_) / len(on_) - sum(off) / len(off),
            "process_cpu_share_added":
                sum(p["process_cpu_share"] for p in phases if p["telemetry"]) / 2
                - sum(p["process_cpu_share"] for p in phases if not p["telemetry"]) / 2}


CIRCLE = {"type": "circle", "radius_m": 1.0, "v_max_mps": 0.5}


def _keep_driving(sup: Any) -> str:
    """Start another circle if the last one ended, after a reset if an
    earlier phase faulted (a phase measures the loop driving); returns the
    state before."""
    from hil.lockstep import heard_from
    from slipd.safety import State

    state = sup.state
    if state is State.FAULT_STOP:
        sup.wait_for_state(State.FAULT, 10.0)
    if sup.state is State.FAULT:
        # a reset is refused while the robot rolls on after a category 0 stop
        end = time.monotonic() + 10.0
        while sup.loop.moving_s() is not None and time.monotonic() < end:
            time.sleep(0.05)
        try:
            sup.reset()
        except Exception:  # noqa: BLE001 - still rolling: the phase is measured as it is
            return state.value
        end = time.monotonic() + 10.0
        while not heard_from(sup) and time.monotonic() < end:
            time.sleep(0.05)
    if sup.state is State.IDLE:
        try:
            sup.start({**CIRCLE, "turns": 10.0})
            sup.wait_for_state(State.RUNNING, 5.0)
        except Exception:  # noqa: BLE001 - the phase is then measured as it is
            pass
    return state.value


def _window(sup: Any) -> tuple[Any, float, int, float, int]:
    """Start a measurement window on the running daemon: (timer, wall,
    cycles, busy seconds, faults so far) at its start."""
    timer = sup.loop._timer
    timer.reset_stats()
    tel = sup.loop.telemetry
    return (timer, time.monotonic(), tel.cycles, tel.busy_sum_s,
            sum(sup.fault_counts.values()))


def _window_end(sup: Any, start: tuple[Any, float, int, float, int]) -> dict[str, Any]:
    """The window's figures; ``state``: the daemon's at its end; ``fault``:
    one raised during the window."""
    timer, w0, c0, b0, f0 = start
    st = timer.stats()
    tel = sup.loop.telemetry
    cycles = tel.cycles - c0
    raised = sum(sup.fault_counts.values()) > f0
    return {"seconds": time.monotonic() - w0, "state": sup.state.value,
            "fault": str(sup.fault) if raised and sup.fault is not None else None,
            "miss_rate": st.overruns / max(1, st.cycles), "overruns": int(st.overruns),
            "cycles": int(st.cycles), "skipped_periods": int(st.skipped_periods),
            "p99_jitter_us": st.period_jitter_p99_us, "max_jitter_us": st.period_jitter_max_us,
            "cycle_us": (tel.busy_sum_s - b0) / cycles * 1e6 if cycles else None}


def _dump_phase(sup: Any, in_child: bool) -> dict[str, Any]:
    """A fault dump of the whole ring (``telemetry.recorder_s``, 30 s by
    default) through the daemon's own path, the loop measured from the
    request until the file is in place; ``in_child`` False: written by the
    recording worker thread in the daemon's process, as before the child
    writer (the comparison)."""
    from slipd.safety import FaultCode, make_fault

    sup.recordings_in_child = in_child
    state_before = _keep_driving(sup)
    before = sup.status()["recording"]["fault_dumps"]
    rows = len(sup.recorder)
    start = _window(sup)
    sup._dump_fault_recording(make_fault(FaultCode.IMU_STALE, "bench/loop.py: a fault "
                                         "dump's size, no fault"))
    sup.flush_recordings()
    row = _window_end(sup, start)
    rec = sup.status()["recording"]
    # A fault during the phase dumps too: more than one file may be written.
    row.update(writer="child process" if in_child else "worker thread in the daemon",
               rows=rows, state_before=state_before, written=rec["fault_dumps"] > before,
               dumps_written=rec["fault_dumps"] - before, error=rec["error"])
    if rec["last_fault_dump"]:
        row["bytes"] = os.path.getsize(rec["last_fault_dump"])
        os.unlink(rec["last_fault_dump"])
    sup.recordings_in_child = True
    return row


def _telemetry_phase(sup: Any, phase_s: float) -> dict[str, Any]:
    """The live view with a client subscribed to every channel and the
    metrics endpoint scraped at 5 Hz, for ``phase_s``."""
    from slipd.telemetry.live import LiveServer
    from slipd.telemetry.metrics_server import MetricsServer

    state_before = _keep_driving(sup)
    live = LiveServer(sup, "127.0.0.1", 0, sup.cfg.telemetry.live_decimation).start()
    metrics = MetricsServer(sup, "127.0.0.1", 0).start()
    try:
        client = subprocess.Popen([sys.executable, "-c", _TELEMETRY_CLIENT, live.url,
                                   metrics.url, repr(phase_s + 1.0), "0.2"],
                                  stdout=subprocess.PIPE, text=True,
                                  cwd=Path(__file__).resolve().parent)
        time.sleep(1.0)  # connected and subscribed before measuring
        start = _window(sup)
        time.sleep(phase_s)
        row = _window_end(sup, start)
        out = client.communicate(timeout=phase_s + 30)[0]
        row["client"] = json.loads(out) if out.strip() else None
        row["live_rows_published"] = live.published
        row["state_before"] = state_before
    finally:
        live.stop()
        metrics.stop()
    return row


def _gil_hog_phase(sup: Any, phase_s: float) -> dict[str, Any]:
    """The GIL hog (bench/gil_hog.py) in the daemon's process for ``phase_s``."""
    from gil_hog import GilHog

    state_before = _keep_driving(sup)
    start = _window(sup)
    with GilHog() as hog:
        time.sleep(phase_s)
    row = _window_end(sup, start)
    row["gil_holds_50ms"] = hog.holds
    row["state_before"] = state_before
    return row


def _phases(sup: Any, phase_s: float) -> dict[str, Any]:
    """The issue's conditions, one after the other on the running daemon;
    last, the dump written in the daemon's process, which may starve the
    loop into a fault (its row says so; the run's validity is judged
    before it)."""
    out: dict[str, Any] = {"dump": _dump_phase(sup, in_child=True)}
    try:
        import foxglove  # noqa: F401 - imported (a native library) before measuring
        import prometheus_client  # noqa: F401
        import websockets  # noqa: F401
    except ImportError as exc:
        out["telemetry"] = {"skipped": f"needs the [telemetry] extra and websockets: {exc}"}
    else:
        out["telemetry"] = _telemetry_phase(sup, phase_s)
    out["gil_hog"] = _gil_hog_phase(sup, phase_s)
    out["dump_in_thread"] = _dump_phase(sup, in_child=False)
    return out


def _rt_thread(args: argparse.Namespace, cfg: Any, separate: bool) -> dict[str, Any]:
    """RtLoop's own thread on the daemon's configuration, robot and bus
    (bench/rt_thread.py), after the daemon closed and with the sleep loop
    beside it as beside the daemon: --seconds driving, then --phase-s under
    the GIL hog. Only where FrameIo has a socket (the robot in its own
    process): the in-process virtual bus has none."""
    if args.no_rt_thread:
        return {"skipped": "--no-rt-thread"}
    if not separate:
        return {"skipped": "robot in process: the virtual bus has no socket for FrameIo"}
    import rt_thread

    sleeper = subprocess.Popen([sys.executable, "-c", _SLEEP_LOOP, str(args.rate),
                                str(args.seconds + args.phase_s + 1.0)],
                               stdout=subprocess.PIPE, text=True)
    try:
        return rt_thread.measure(cfg, args.seconds, args.phase_s)
    except (RuntimeError, OSError) as exc:
        return {"skipped": f"RtLoop did not run: {exc}"}
    finally:
        sleeper.communicate(timeout=args.seconds + args.phase_s + 60)


def _rt_keys(rt: dict[str, Any], bare: dict[str, Any],
             transport: dict[str, Any] | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The rt_* keys and their ratios: each miss rate over RtLoop's plain
    one (target <= 1.2x) and the bare timer's (<= 1.5x), the GIL hog's p99
    jitter over the bare timer's (<= 1.5x), the loop thread's CPU share
    above the bare timer's plus the transport floor (target <= 0.02)."""
    plain, hog = rt.get("plain"), rt.get("gil_hog")
    keys: dict[str, Any] = {
        "rt_miss_rate": None if plain is None else plain["miss_rate"],
        "rt_miss_rate_gil_hog": None if hog is None else hog["miss_rate"],
        "rt_p99_jitter_us_gil_hog": None if hog is None else hog["p99_jitter_us"],
        "rt_cpu_share": None if plain is None else plain["cpu_share"],
        "rt_cycle_us": None if plain is None else plain["cycle_us"],
    }
    ratios: dict[str, Any] = {}
    if plain is not None:
        ratios["rt_miss_rate"] = {"over_rt_plain": 1.0,
                                  "over_bare_timer": _over(plain["miss_rate"], bare["miss_rate"])}
        floor = bare["cpu_share"] + (0.0 if transport is None else transport["cpu_share"])
        ratios["rt_cpu_share"] = {"above_floor": plain["cpu_share"] - floor, "floor": floor}
    if plain is not None and hog is not None:
        ratios["rt_miss_rate_gil_hog"] = {
            "over_rt_plain": _over(hog["miss_rate"], plain["miss_rate"]),
            "over_bare_timer": _over(hog["miss_rate"], bare["miss_rate"])}
        ratios["rt_p99_jitter_us_gil_hog"] = {
            "over_rt_plain": _over(hog["p99_jitter_us"], plain["p99_jitter_us"]),
            "over_bare_timer": _over(hog["p99_jitter_us"], bare["p99"])}
    return keys, ratios


def _transport_floor(args: argparse.Namespace) -> dict[str, Any]:
    """The udp_multicast transport's kernel cost per period, without the
    daemon (after it, for up to 10 s)."""
    out = subprocess.run([sys.executable, "-c", _TRANSPORT_FLOOR, str(args.rate),
                          str(min(args.seconds, 10.0)), "239.74.163.3",
                          str(args.realtime_priority), _ECHO_ROBOT],
                         stdout=subprocess.PIPE, text=True, timeout=args.seconds + 60, check=True,
                         cwd=Path(__file__).resolve().parent)  # not the source tree's slipd/
    return json.loads(out.stdout)


def _bare_timer(args: argparse.Namespace) -> dict[str, Any]:
    """Run the bare RateTimer for --seconds at --rate (after the daemon: not
    competing with it for the cores)."""
    cpus = str(args.cpu) if args.cpu >= 0 else ""
    out = subprocess.run([sys.executable, "-c", _BARE_TIMER, str(args.rate), str(args.seconds),
                          str(args.spin_us), str(args.realtime_priority), cpus],
                         stdout=subprocess.PIPE, text=True, timeout=args.seconds + 60, check=True,
                         cwd=Path(__file__).resolve().parent)  # not the source tree's slipd/
    return json.loads(out.stdout)


def _over(a: float, b: float) -> float | None:
    """a / b; 1 when both are 0, None (JSON null) when only b is."""
    if b > 0:
        return a / b
    return 1.0 if a == 0 else None


def _thread_cpu_s(tids: list[int]) -> float:
    """utime + stime of these threads of this process [s]."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for tid in tids:
        try:
            fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15)
    return total / tick


def _thread_cpu_each(tids: list[int]) -> dict[int, tuple[float, float]]:
    """Per thread: (on-CPU time, run-queue wait time) [s] from schedstat (ns)."""
    out: dict[int, tuple[float, float]] = {}
    for tid in tids:
        try:
            run_ns, wait_ns, _ = Path(f"/proc/self/task/{tid}/schedstat").read_text().split()
        except (OSError, ValueError):
            continue
        out[tid] = (int(run_ns) * 1e-9, int(wait_ns) * 1e-9)
    return out


def _thread_names(tids: list[int]) -> dict[int, str]:
    import threading

    names = {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}
    return {tid: names.get(tid, str(tid)) for tid in tids}


def _process_cpu_s() -> float:
    t = os.times()
    return t.user + t.system


# CiA 402 on the wall clock of a loaded machine: room for the drives' answers
# (SYNCs unanswered) and for slipd's heartbeat the drives consume
CIA402_DRIVES = {"protocol": "cia402", "left_node_id": 1, "right_node_id": 2,
                 "sync_miss_limit": 1000, "drive_consumer_timeout_s": 1.0}


def _config(channel: str, interface: str, imu: str, state: str, args: argparse.Namespace,
            drives: str = "odrive") -> Any:
    from slipd import config

    return config.from_dict({
        "can": {"interface": interface, "channel": channel, "batch_io": not args.no_batch_io},
        "imu": {"port": imu},
        "loop": {"rate_hz": args.rate, "realtime_priority": args.realtime_priority,
                 "cpu_affinity": [args.cpu] if args.cpu >= 0 else [], "lock_memory": True,
                 "overrun_streak_limit": 100000, "stall_fault_s": 0.0,
                 "spin_us": args.spin_us},
        "drives": {"heartbeat_timeout_s": 0.5, "encoder_timeout_s": 0.1,
                   **(CIA402_DRIVES if drives == "cia402" else {})},
        "state": {"directory": state, "checkpoint_period_s": 30.0},
        "governor": {"enabled": not args.no_governor},
    })


class _RobotProcess:
    def __init__(self, encoder_period_s: float, imu_link: str, drives: str = "odrive") -> None:
        self.p = subprocess.Popen(
            [str(Path(sys.executable).with_name("slipd")), "virtual-robot", "--floor", "floor-a",
             "--can-interface", "udp_multicast", "--can-channel", GROUP,
             "--position-fix-udp", f"127.0.0.1:{FIX_PORT}",
             "--encoder-period-s", repr(encoder_period_s), "--imu-link", imu_link,
             "--drives", drives],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        self.imu_path = ""
        while True:
            line = self.p.stdout.readline()
            if not line:
                raise RuntimeError("virtual-robot exited during start-up")
            if line.startswith("imu:"):
                self.imu_path = line.split(":", 1)[1].strip()
            if line.strip() == "ready":
                break

    def close(self) -> None:
        self.p.terminate()
        try:
            self.p.wait(10)
        except subprocess.TimeoutExpired:
            self.p.kill()


def bench(args: argparse.Namespace, drives: str = "odrive") -> dict[str, Any]:
    """One whole run with ``drives`` (odrive, cia402) on the virtual robot."""
    from firmware_io.netns import loopback_only
    from slipd.safety import State
    from slipd.supervisor import Supervisor

    separate = loopback_only() and not args.in_process
    state_dir = tempfile.mkdtemp(prefix="slipd-bench-")
    robot: Any
    fixes = None
    if separate:
        robot = _RobotProcess(args.encoder_period_s, os.path.join(state_dir, "imu0"), drives)
        cfg = _config(GROUP, "udp_multicast", robot.imu_path, state_dir, args, drives)
    else:
        from hil.robot import VirtualRobot

        robot = VirtualRobot(floor="floor-a", can_channel="bench-loop", seed=3,
                             encoder_period_s=args.encoder_period_s, drives=drives).start()
        cfg = _config("bench-loop", "virtual", robot.imu_path, state_dir, args, drives)
    sup = Supervisor(cfg).open()
    try:
        if separate:
            from slipd.position_udp import FixListener

            fixes = FixListener("127.0.0.1", FIX_PORT, sup.position_fix, time.monotonic,
                                cfg.estimation.fix_max_age_s, cfg.position.max_clock_offset_s)
        else:
            robot.on_position_fix = lambda t, x, y: sup.position_fix(x, y, t)
        deadline = time.monotonic() + 10
        while True:
            try:
                # the main measurement and the A/B; the phases start more
                # circles if they need them (plans stay under 240 s)
                drive_s = args.seconds + 4 * args.telemetry_ab + 10 + 2 * args.phase_s
                turns = min(drive_s, 240.0) * 0.5 / (2 * math.pi)
                sup.start({**CIRCLE, "turns": turns})
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        if sup.wait_for_state(State.RUNNING, 5.0) is not State.RUNNING:
            raise RuntimeError(f"daemon did not start driving: {sup.fault}")
        time.sleep(1.0)  # settle: arming and acceleration are not the steady state
        sup.loop._timer.reset_stats()
        tids = sup.thread_ids()
        sleeper = subprocess.Popen([sys.executable, "-c", _SLEEP_LOOP, str(args.rate),
                                    str(args.seconds)], stdout=subprocess.PIPE, text=True)
        each0 = _thread_cpu_each(tids)
        cpu0, pcpu0, w0 = _thread_cpu_s(tids), _process_cpu_s(), time.monotonic()
        cyc0, busy0 = sup.loop.telemetry.cycles, sup.loop.telemetry.busy_sum_s
        time.sleep(args.seconds)
        cpu1, pcpu1, w1 = _thread_cpu_s(tids), _process_cpu_s(), time.monotonic()
        each1 = _thread_cpu_each(tids)
        names = _thread_names(tids)
        link_name = type(sup.loop.link).__name__ if sup.loop.link is not None else None
        stats = sup.loop._timer.stats()
        cycles = sup.loop.telemetry.cycles - cyc0
        cycle_us = (sup.loop.telemetry.busy_sum_s - busy0) / max(1, cycles) * 1e6
        status = sup.status()
        sleep_out = json.loads(sleeper.communicate(timeout=args.seconds + 30)[0])
        ab = _telemetry_ab(sup, args.telemetry_ab) if args.telemetry_ab > 0 else None
        if ab is not None and sup.fault is not None:
            status = sup.status()  # a fault during the A/B invalidates the run too
        # Each phase says whether it faulted the daemon (a finding, not an
        # invalid run: the next phase resets and drives again).
        phases = _phases(sup, args.phase_s) if args.phase_s > 0 else None
        sup.stop()
        sup.wait_for_state({State.IDLE, State.FAULT}, 10.0)
    finally:
        if fixes is not None:
            fixes.close()
        sup.close()
        try:
            rt = _rt_thread(args, cfg, separate) if drives == "odrive" else \
                {"skipped": "RtLoop takes ODrive drives only so far"}
            # The machine's floor under the background the daemon had: the
            # robot still stepping its plant and the sleep loop beside it.
            sleeper = subprocess.Popen([sys.executable, "-c", _SLEEP_LOOP, str(args.rate),
                                        str(args.seconds)], stdout=subprocess.PIPE, text=True)
            bare = _bare_timer(args)
            sleeper.communicate(timeout=args.seconds + 30)
        finally:
            if separate:
                robot.close()
            else:
                robot.stop()
    bare_alone = _bare_timer(args)
    transport = _transport_floor(args) if separate else None
    wall = w1 - w0
    cpu_share = (cpu1 - cpu0) / wall
    threads = {
        names[tid]: {"cpu_share": (each1[tid][0] - each0[tid][0]) / wall,
                     "runqueue_wait_share": (each1[tid][1] - each0[tid][1]) / wall}
        for tid in tids if tid in each0 and tid in each1
    }
    miss_rate = stats.overruns / max(1, stats.cycles)

    def phase(name: str, key: str) -> float | None:
        row = (phases or {}).get(name) or {}
        return row.get(key)

    issue_keys = {
        "miss_rate_dump": phase("dump", "miss_rate"),
        "miss_rate_dump_in_thread": phase("dump_in_thread", "miss_rate"),
        "miss_rate_telemetry": phase("telemetry", "miss_rate"),
        "miss_rate_gil_hog": phase("gil_hog", "miss_rate"),
        "p99_jitter_us_gil_hog": phase("gil_hog", "p99_jitter_us"),
    }
    # Each condition against the daemon's plain figure and the machine's
    # floor, same run (targets: <= 1.2x and <= 1.5x; p99 jitter <= 1.5x).
    def against(key: str, v: float) -> dict[str, float | None]:
        plain, floor = ((stats.period_jitter_p99_us, bare["p99"]) if key.startswith("p99")
                        else (miss_rate, bare["miss_rate"]))
        return {"over_daemon": _over(v, plain), "over_bare_timer": _over(v, floor)}

    ratios = {k: None if v is None else against(k, v) for k, v in issue_keys.items()}
    rt_keys, rt_ratios = _rt_keys(rt, bare, transport)
    ratios.update(rt_ratios)
    return {
        "p99_jitter_us": stats.period_jitter_p99_us,
        "miss_rate": miss_rate,
        "cpu_share": cpu_share,
        "p99_jitter_us_sleep_loop": sleep_out["p99"],
        "p99_jitter_us_bare_timer": bare["p99"],
        "miss_rate_bare_timer": bare["miss_rate"],
        "cpu_share_bare_timer": bare["cpu_share"],
        # the HIL transport's kernel cost alone (sends + drain, no daemon)
        "cpu_share_transport_floor": None if transport is None else transport["cpu_share"],
        # daemon / bare timer: 1 = the daemon's loop is as punctual as this
        # machine allows (null: the bare timer had none and the daemon some)
        "p99_jitter_over_bare_timer": _over(stats.period_jitter_p99_us, bare["p99"]),
        "miss_rate_over_bare_timer": _over(miss_rate, bare["miss_rate"]),
        # the loop thread's CPU share, telemetry off vs on (null: not run)
        "telemetry_ab": ab,
        # the whole period, wake-up to the torques sent, mean [us]
        "cycle_us": cycle_us,
        **issue_keys,
        **rt_keys,
        "ratios": ratios,
        "details": {
            "rt_thread": rt,
            "phases": phases,
            "drives": drives, "drive_link": link_name,
            "seconds": wall, "rate_hz": args.rate, "cycles": cycles,
            "encoder_period_s": args.encoder_period_s,
            "governor": not args.no_governor, "spin_us": args.spin_us,
            "batch_io": not args.no_batch_io,
            "robot": "separate process, udp_multicast in a private netns" if separate
            else "same process, python-can virtual bus (shares the GIL)",
            "p50_jitter_us": stats.period_jitter_p50_us,
            "max_jitter_us": stats.period_jitter_max_us,
            "latency_p99_us": stats.latency_p99_us, "latency_max_us": stats.latency_max_us,
            "overruns": int(stats.overruns), "skipped_periods": int(stats.skipped_periods),
            "daemon_threads": len(tids),
            "threads": threads,
            "process_cpu_share": (pcpu1 - pcpu0) / wall,
            "busy_mean_us": status["loop"]["busy_mean_us"],
            "busy_max_us": status["loop"]["busy_max_us"],
            "gc": status["loop"]["gc"], "realtime_denied": status["loop"]["realtime_denied"],
            "state_at_end": status["state"], "fault": status["fault"],
            "sleep_loop": sleep_out,
            "bare_timer": bare,
            "bare_timer_alone": bare_alone,
            "transport_floor": transport,
        },
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--realtime-priority", type=int, default=50,
                   help="SCHED_FIFO priority of the loop thread (0 = off)")
    p.add_argument("--encoder-period-s", type=float, default=0.002,
                   help="the virtual drives' encoder-estimate period [s] (default 2 ms: 500 Hz "
                   "per drive; see the module docstring)")
    p.add_argument("--spin-us", type=float, default=50.0,
                   help="loop.spin_us: busy-wait before each deadline [us] (default 50, the "
                   "daemon's default; 0 = sleep all the way)")
    p.add_argument("--no-governor", action="store_true",
                   help="[governor] enabled = false (mu_hat is still estimated)")
    p.add_argument("--no-batch-io", action="store_true",
                   help="[can] batch_io = false: drain and send frame by frame through "
                        "python-can (the A/B of the core's batch I/O)")
    p.add_argument("--cpu", type=int, default=-1, help="pin the loop thread to this CPU")
    p.add_argument("--telemetry-ab", type=float, default=0.0, metavar="S",
                   help="after the main measurement, on the same daemon: telemetry off / on "
                        "/ off / on for S seconds each (on: live view with a client "
                        "subscribed to every channel, metrics scraped at 1 Hz); needs the "
                        "[telemetry] extra and websockets")
    p.add_argument("--phase-s", type=float, default=15.0, metavar="S",
                   help="after the main measurement, on the same daemon: a 30 s fault dump "
                        "written by the recording worker thread, then by the child writer "
                        "(each measured until written), every live channel subscribed with "
                        "metrics scraped at 5 Hz for S seconds, a GIL hog for S seconds "
                        "(0 = skip; the keys are then null)")
    p.add_argument("--drives", default="odrive", choices=("odrive", "cia402", "both"),
                   help="the virtual robot's drives: ODrives, CiA 402 nodes 1 and 2, or both "
                        "one after the other (cycle_us and cpu_share compared)")
    p.add_argument("--no-rt-thread", action="store_true",
                   help="skip RtLoop's own thread (bench/rt_thread.py), measured after the "
                        "daemon for --seconds and under the GIL hog for --phase-s")
    p.add_argument("--in-process", action="store_true",
                   help="robot in this process on the virtual bus (no netns)")
    p.add_argument("--no-netns", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if not args.in_process and not args.no_netns and os.environ.get("SLIPD_BENCH_NETNS") != "1":
        from firmware_io.netns import isolated_command, unshare_available

        ok, reason = unshare_available()
        if ok:
            env = dict(os.environ, SLIPD_BENCH_NETNS="1")
            return subprocess.call(isolated_command([sys.executable, *sys.argv]), env=env)
        print(f"bench/loop.py: no private network namespace ({reason}); robot in process",
              file=sys.stderr)
        args.in_process = True
    runs = ("odrive", "cia402") if args.drives == "both" else (args.drives,)
    results = {drives: bench(args, drives) for drives in runs}
    invalid = False
    for drives, res in results.items():
        invalid = _report(args, drives, res) or invalid
    out: dict[str, Any] = results[runs[0]] if len(runs) == 1 else dict(results)
    if len(runs) == 2:
        o, c = results["odrive"], results["cia402"]
        out["cia402_over_odrive"] = cmp = {
            "cycle_us": _over(c["cycle_us"], o["cycle_us"]),
            "cpu_share": _over(c["cpu_share"], o["cpu_share"]),
            "miss_rate": _over(c["miss_rate"], o["miss_rate"]),
        }
        print(f"CiA 402 against ODrive, same run: cycle {c['cycle_us']:.0f} / "
              f"{o['cycle_us']:.0f} us, loop CPU {c['cpu_share'] * 100:.1f} / "
              f"{o['cpu_share'] * 100:.1f} % of a core, misses {c['miss_rate'] * 100:.3f} / "
              f"{o['miss_rate'] * 100:.3f} %; ratios " + ", ".join(
                  f"{k} {'n/a' if v is None else f'{v:.2f}x'}" for k, v in cmp.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")
    return 1 if invalid else 0


def _report(args: argparse.Namespace, drives: str, res: dict[str, Any]) -> bool:
    """Print one run; True if the daemon faulted during it (an invalid run)."""
    d = res["details"]
    print(f"[{drives} drives, link {d['drive_link']}]")
    print(f"slipd loop at {args.rate:g} Hz for {d['seconds']:.1f} s ({d['cycles']} cycles); "
          f"robot: {d['robot']}")
    print(f"  daemon     : jitter p50 {d['p50_jitter_us']:.0f} us, p99 {res['p99_jitter_us']:.0f} "
          f"us, max {d['max_jitter_us']:.0f} us; misses {res['miss_rate'] * 100:.3f} %; "
          f"CPU {res['cpu_share'] * 100:.1f} % of one core")
    s = d["sleep_loop"]
    print(f"  sleep loop : jitter p50 {s['p50']:.0f} us, p99 {s['p99']:.0f} us, max "
          f"{s['max']:.0f} us; misses {s['miss_rate'] * 100:.3f} %")
    b = d["bare_timer"]
    print(f"  bare timer : jitter p50 {b['p50']:.0f} us, p99 {b['p99']:.0f} us, max "
          f"{b['max']:.0f} us; misses {b['miss_rate'] * 100:.3f} %; CPU "
          f"{b['cpu_share'] * 100:.1f} % (the machine's floor under the daemon's background: "
          f"robot and sleep loop running)")
    a = d["bare_timer_alone"]
    print(f"  bare alone : jitter p50 {a['p50']:.0f} us, p99 {a['p99']:.0f} us, max "
          f"{a['max']:.0f} us; misses {a['miss_rate'] * 100:.3f} %")

    t = d["transport_floor"]
    if t is not None:
        print(f"  transport  : sending the two torque frames {t['send_us']:.0f} us, draining "
              f"{t['frames_per_period']:.1f} frames {t['drain_us']:.0f} us per period: CPU "
              f"{t['cpu_share'] * 100:.1f} % (udp_multicast's kernel cost, no daemon)")
        floor = b["cpu_share"] + t["cpu_share"]
        print(f"  daemon CPU above the floor (timer spin + transport = {floor * 100:.1f} %): "
              f"{(res['cpu_share'] - floor) * 100:.1f} % of one core")

    def times(x: float | None) -> str:
        return "n/a (the bare timer missed none)" if x is None else f"{x:.2f}x"

    print(f"  daemon / bare timer: p99 jitter {times(res['p99_jitter_over_bare_timer'])}, "
          f"misses {times(res['miss_rate_over_bare_timer'])}")
    ratio = s["p99"] / max(res["p99_jitter_us"], 1e-9)
    print(f"  p99 jitter ratio (sleep / daemon): {ratio:.1f}x; loop busy mean "
          f"{d['busy_mean_us']:.0f} us, max {d['busy_max_us']:.0f} us")
    print("  daemon threads (CPU share of one core): " + ", ".join(
        f"{name} {t['cpu_share'] * 100:.1f} %" for name, t in d["threads"].items()))
    ab = res["telemetry_ab"]
    if ab is not None:
        print(f"  telemetry A/B ({ab['phase_s']:g} s phases, off/on/off/on): loop thread CPU "
              f"off {ab['loop_cpu_share_off'] * 100:.2f} %, on "
              f"{ab['loop_cpu_share_on'] * 100:.2f} %: added "
              f"{ab['loop_cpu_share_added'] * 100:+.2f} % of a core (process "
              f"{ab['process_cpu_share_added'] * 100:+.2f} %)")
        for ph in ab["phases"]:
            extra = ""
            if ph["telemetry"]:
                c = ph.get("client") or {}
                extra = (f"; live thread {ph['live_thread_cpu_share'] * 100:.2f} %, "
                         f"{c.get('messages', 0)} messages on {c.get('channels', 0)} channels, "
                         f"{c.get('scrapes', 0)} scrapes")
            print(f"    {'on ' if ph['telemetry'] else 'off'}: loop "
                  f"{ph['loop_cpu_share'] * 100:.2f} %, process "
                  f"{ph['process_cpu_share'] * 100:.2f} %; jitter p99 "
                  f"{ph['p99_jitter_us']:.0f} us, max {ph['max_jitter_us']:.0f} us, misses "
                  f"{ph['miss_rate'] * 100:.3f} %; {ph['state']}{extra}")
    print(f"  cycle (wake-up to torques sent): {res['cycle_us']:.0f} us mean")
    for name, ph in (d["phases"] or {}).items():
        if isinstance(ph, dict) and "skipped" in ph:
            print(f"  {name:15s}: skipped ({ph['skipped']})")
            continue
        extra = ""
        if not isinstance(ph, dict):
            continue
        if name.startswith("dump"):
            extra = (f"; {ph['rows']} rows by the {ph['writer']}, written "
                     f"{'yes' if ph['written'] else 'NO ' + ph['error']}")
        elif name == "gil_hog":
            extra = f"; {ph['gil_holds_50ms']} GIL holds of 50 ms"
        print(f"  {name:15s}: {ph['seconds']:.1f} s, misses {ph['miss_rate'] * 100:.3f} % "
              f"({ph['overruns']} of {ph['cycles']}), jitter p99 {ph['p99_jitter_us']:.0f} us, "
              f"max {ph['max_jitter_us']:.0f} us; {ph['state_before']} -> {ph['state']}{extra}"
              + (f"; FAULTED: {ph['fault']}" if ph["fault"] else ""))
    for k, r in res["ratios"].items():
        if r is not None and "over_daemon" in r:
            print(f"    {k}: {times(r['over_daemon'])} the daemon's plain figure, "
                  f"{times(r['over_bare_timer'])} the bare timer's")
    rt = d["rt_thread"]
    if "skipped" in rt:
        print(f"  RtLoop thread  : skipped ({rt['skipped']})")
    else:
        for name in ("plain", "gil_hog"):
            w = rt[name]
            if w is None:
                continue
            print(f"  RtLoop {name:8s}: {w['seconds']:.1f} s, misses {w['miss_rate'] * 100:.3f} % "
                  f"({w['overruns']} of {w['cycles']}), jitter p99 {w['p99_jitter_us']:.0f} us, "
                  f"max {w['max_jitter_us']:.0f} us; loop thread CPU {w['cpu_share'] * 100:.2f} "
                  f"%, cycle (drain to sent) {w['cycle_us']:.1f} us mean, "
                  f"{w['busy_max_us']:.0f} us max; supervisor thread (beat, ring, events; "
                  f"outside the period) {w['supervisor_cpu_share'] * 100:.2f} %; {w['state']}")
        print(f"    ({rt['transport']}; faults {len(rt['faults'])}; ring rows read "
              f"{rt['ring_rows_read']}; state at end {rt['state_at_end']})")
        for k in ("rt_miss_rate", "rt_miss_rate_gil_hog", "rt_p99_jitter_us_gil_hog"):
            r = res["ratios"].get(k)
            if r is not None:
                print(f"    {k}: {times(r['over_rt_plain'])} RtLoop's plain figure (target "
                      f"<= 1.2x), {times(r['over_bare_timer'])} the bare timer's (<= 1.5x)")
        c = res["ratios"].get("rt_cpu_share")
        if c is not None:
            print(f"    rt_cpu_share: {res['rt_cpu_share'] * 100:.2f} % against the floor "
                  f"(bare timer + transport) {c['floor'] * 100:.2f} %: "
                  f"{c['above_floor'] * 100:+.2f} % of a core (target <= +2 %)")
    if d["realtime_denied"]:
        print(f"  not granted: {'; '.join(d['realtime_denied'])}")
    if d["fault"] is not None:
        # A faulted daemon idles through the rest of the run: its figures
        # measure an idle loop, not the controller.
        print(f"  INVALID RUN: the daemon faulted during the measurement: "
              f"{d['fault']['name']}: {d['fault']['reason']}", file=sys.stderr)
        return True
    return False


if __name__ == "__main__":
    sys.exit(main())
