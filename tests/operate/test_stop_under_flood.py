"""A stop always gets through (issue 12, item 1): root's estop is answered
within p99 < 50 ms and max < 100 ms while a status-only user holds 500
connections, floods zero-length frames, and a 240 m line (near
limits.plan_max_mb) is being planned.

A real-time test: the daemon (a lockstep rig stepped at real time, with the
control server) runs in this process, every client in a process of its own.
The bounds are the issue's; they hold because nothing a client sends makes
the server thread sleep or wait (slipd.control.server), not because the
machine is idle.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from polling import wait_until

from hil.lockstep import heard_from, lockstep_rig
from slipd.control.client import control_socket_path
from slipd.control.handler import CommandHandler
from slipd.control.server import ControlServer
from slipd.supervisor import CommandError

CLIENTS = Path(__file__).with_name("flood_clients.py")
NOBODY = 65534
ROUNDS = 100


def _spawn(*args: str, user: int | None = None) -> subprocess.Popen:
    """A client process; ``user``: as that uid, in the socket's group."""
    who = ["--as", f"{user}:{NOBODY}"] if user is not None else []
    return subprocess.Popen([sys.executable, str(CLIENTS), *who, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.skipif(os.getuid() != 0, reason="needs root to run the flood as another uid")
def test_estop_latency_under_connection_frame_and_plan_floods():
    d = tempfile.mkdtemp(prefix="slipd-flood-")
    os.chmod(d, 0o755)  # the status-only user must reach the socket
    path = str(Path(d) / "slipd.sock")
    procs: list[subprocess.Popen] = []
    with lockstep_rig("floor-a", seed=3, state_dir=str(Path(d) / "state")) as ls:
        # As `slipd run` serves it: the public socket for the service group,
        # the control socket beside it for root and the daemon's user.
        server = ControlServer(path, CommandHandler(ls.sup, (CommandError,)), group=NOBODY,
                               control_path=control_socket_path(path)).start()
        try:
            ls.start_background(speed=1.0)
            wait_until(lambda: heard_from(ls.sup), 10.0, what="drives heard from")
            procs.append(_spawn("hold", path, "500", user=NOBODY))
            # Another status-only uid: the holder has used up its own limit.
            procs.append(_spawn("zeros", path, user=NOBODY - 1))
            # Both floods are on: the holder at its per-uid limit and refused
            # beyond it, the zero-frame flood answered.
            wait_until(lambda: server.counters["refused"] >= 400
                       and server.counters["errors"] >= 1000, 30.0, what="floods running")
            refused0, errors0 = server.counters["refused"], server.counters["errors"]
            t0 = time.monotonic()
            est = _spawn("estops", path, str(ROUNDS))
            out, err = est.communicate(timeout=600)
            elapsed = time.monotonic() - t0
            assert est.returncode == 0, err
            result = json.loads(out)
            counters = dict(server.counters)
        finally:
            for p in procs:
                p.kill()
                p.wait()
            server.stop()
    lat = np.asarray(result["latencies_s"])
    p50, p99, mx = (float(np.percentile(lat, 50)), float(np.percentile(lat, 99)),
                    float(lat.max()))
    figures = {"rounds": len(lat), "p50_ms": p50 * 1e3, "p99_ms": p99 * 1e3, "max_ms": mx * 1e3,
               "plan_outcomes": result["plan_outcomes"],
               "refused_during": counters["refused"] - refused0,
               "flood_errors_during": counters["errors"] - errors0, "elapsed_s": elapsed,
               "deferred_s": counters["deferred_s"]}
    print("estop under flood:", json.dumps(figures))
    assert len(lat) == ROUNDS
    # The floods went on all through the measurement.
    assert figures["refused_during"] > 100 and figures["flood_errors_during"] > 100, figures
    assert p99 < 0.050, figures
    assert mx < 0.100, figures
