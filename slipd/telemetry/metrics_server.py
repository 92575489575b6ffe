"""The Prometheus endpoint (``[telemetry] metrics``; needs prometheus-client,
the ``[telemetry]`` extra): ``GET /metrics`` on 127.0.0.1 by default.

Nothing runs between scrapes: each scrape, in prometheus-client's HTTP
server thread, reads the rows the loop recorded since the last one from the
flight recorder's ring buffer (the period jitter histogram) and the
supervisor's status (the rest), as a ``slipctl status`` would. The loop
thread is not involved. A scrape interval longer than ``recorder_s`` loses
the rows the ring overwrote in between (counted in
``slipd_loop_rows_unseen_total``). Read-only: the endpoint changes nothing.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np

from slipd.safety import State
from slipd.telemetry import is_loopback

log = logging.getLogger("slipd.telemetry")

# Period jitter |t_k - t_(k-1) - period| [s]: bucket bounds from 10 us (a
# good RT kernel) to 10 ms (a missed period or worse).
JITTER_BUCKETS_S = (1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)


class _Collector:
    """prometheus-client's custom collector protocol (collect() -> metric families)."""

    def __init__(self, sup: Any) -> None:
        self.sup = sup
        self._lock = threading.Lock()  # scrapes may come concurrently
        self._cursor = 0
        self._last_t: float | None = None
        self._counts = np.zeros(len(JITTER_BUCKETS_S) + 1, dtype=np.int64)
        self._sum_s = 0.0
        self._unseen = 0

    def _follow_jitter(self) -> None:
        rec = self.sup.recorder
        if rec is None:
            return
        first, rows = rec.rows_since(self._cursor)
        if first > self._cursor:
            self._unseen += first - self._cursor
            self._last_t = None  # a gap: the first delta would span it
        self._cursor = first + rows.shape[0]
        if rows.shape[0] == 0:
            return
        t = rows[:, rec.fields.index("t_s")]
        if self._last_t is not None:
            t = np.concatenate(([self._last_t], t))
        self._last_t = float(t[-1])
        jitter = np.abs(np.diff(t) - 1.0 / rec.rate_hz)
        jitter = jitter[np.isfinite(jitter)]
        idx = np.searchsorted(np.asarray(JITTER_BUCKETS_S), jitter, side="left")
        self._counts += np.bincount(idx, minlength=len(self._counts))
        self._sum_s += float(jitter.sum())

    def collect(self) -> Iterator[Any]:
        from prometheus_client.core import (
            CounterMetricFamily,
            HistogramMetricFamily,
        )

        with self._lock:
            self._follow_jitter()
            cum = np.cumsum(self._counts).tolist()
            buckets = [(repr(b), c) for b, c in zip(JITTER_BUCKETS_S, cum, strict=False)]
            buckets.append(("+Inf", cum[-1]))
            h = HistogramMetricFamily("slipd_loop_period_jitter_seconds",
                                      "|loop period - nominal period| per cycle, from the "
                                      "flight recorder's loop times")
            h.add_metric([], buckets, sum_value=self._sum_s)
            yield h
            yield CounterMetricFamily("slipd_loop_rows_unseen",
                                      "recorder rows overwritten between two scrapes "
                                      "(not in the jitter histogram)", value=self._unseen)
        try:
            s = self.sup.status()
        except Exception as exc:  # noqa: BLE001 - not running: the histogram only
            log.debug("metrics: no status (%s)", exc)
            return
        yield from _status_metrics(s, self.sup)


def _num(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def _status_metrics(s: dict[str, Any], sup: Any) -> Iterator[Any]:
    from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

    loop = s["loop"]
    yield CounterMetricFamily("slipd_loop_cycles", "control cycles run",
                              value=_num(loop.get("cycles", 0)))
    yield CounterMetricFamily("slipd_loop_overruns", "missed loop deadlines",
                              value=_num(loop.get("overruns", 0)))
    yield GaugeMetricFamily("slipd_loop_period_jitter_p99_seconds",
                            "the loop timer's p99 period jitter",
                            value=_num(loop.get("period_jitter_p99_us", math.nan)) * 1e-6)
    st = GaugeMetricFamily("slipd_state", "the supervisor's state (1: current)",
                           labels=["state"])
    for state in State:
        st.add_metric([state.value], 1.0 if s["state"] == state.value else 0.0)
    yield st
    faults = CounterMetricFamily("slipd_faults", "faults latched since start, by code",
                                 labels=["code", "name"])
    for (code, name), n in sorted(dict(sup.fault_counts).items()):
        faults.add_metric([str(code), name], n)
    yield faults
    gauges = {
        "bus_voltage_volts": ("bus_voltage_v", "drive DC bus voltage"),
        "fet_temperature_celsius": ("fet_temperature_c", "drive FET temperature"),
        "motor_temperature_celsius": ("motor_temperature_c", "motor temperature"),
    }
    drives = (s.get("health") or {}).get("drives") or []
    for suffix, (key, doc) in gauges.items():
        g = GaugeMetricFamily(f"slipd_drive_{suffix}", doc + " (NaN: not read yet)",
                              labels=["drive"])
        for d in drives:
            g.add_metric([str(d.get("name"))], _num(d.get(key)))
        yield g
    hb = GaugeMetricFamily("slipd_drive_heartbeat_age_seconds", "age of the drive's last "
                           "heartbeat", labels=["drive"])
    malformed = CounterMetricFamily("slipd_drive_malformed_frames", "malformed frames from "
                                    "the drive", labels=["drive"])
    for d in s.get("drives") or []:
        hb.add_metric([str(d.get("name"))], _num(d.get("heartbeat_age_s")))
        malformed.add_metric([str(d.get("name"))], _num(d.get("malformed_frames", 0)))
    yield hb
    yield malformed
    can = s.get("can") or {}
    bus = can.get("bus") or {}
    errors = CounterMetricFamily("slipd_can_errors", "CAN bus errors by kind",
                                 labels=["kind"])
    errors.add_metric(["receive"], _num(can.get("errors", 0)))
    errors.add_metric(["send"], _num(can.get("send_errors", 0)))
    errors.add_metric(["error_frame"], _num(bus.get("error_frames", 0)))
    errors.add_metric(["bus_off"], _num(bus.get("bus_off_count", 0)))
    yield errors
    imu = s.get("imu") or {}
    yield CounterMetricFamily("slipd_imu_bad_checksums", "IMU packets with a bad checksum",
                              value=_num(imu.get("bad_checksums", 0)))
    tr = s.get("traction") or {}
    mu = GaugeMetricFamily("slipd_mu_hat", "estimated peak friction coefficient",
                           labels=["wheel"])
    conf = GaugeMetricFamily("slipd_mu_confidence", "confidence of mu_hat [0, 1]",
                             labels=["wheel"])
    for i, wheel in enumerate(("left", "right")):
        mu.add_metric([wheel], _num((tr.get("mu_hat") or [math.nan] * 2)[i]))
        conf.add_metric([wheel], _num((tr.get("confidence") or [math.nan] * 2)[i]))
    yield mu
    yield conf
    yield GaugeMetricFamily("slipd_weights_norm", "Frobenius norm of the RBF weights",
                            value=_num((s.get("network") or {}).get("weight_norm")))


class MetricsServer:
    """The endpoint; ``start()`` binds (a port in use: OSError, one line)."""

    def __init__(self, sup: Any, address: str = "127.0.0.1", port: int = 9108) -> None:
        self.sup, self.address, self.port = sup, address, int(port)
        self._httpd: Any | None = None
        self.thread: threading.Thread | None = None

    def start(self) -> MetricsServer:
        try:
            from prometheus_client import CollectorRegistry, start_http_server
        except ImportError:
            raise RuntimeError("telemetry.metrics needs prometheus-client: "
                               "pip install 'slipd[telemetry]'") from None
        if not is_loopback(self.address):
            log.warning("metrics endpoint on %s:%d is reachable from other machines "
                        "(telemetry.allow_remote); it is not authenticated",
                        self.address, self.port)
        # A registry of our own: nothing of the process's default one.
        registry = CollectorRegistry(auto_describe=False)
        registry.register(_Collector(self.sup))  # type: ignore[arg-type]
        try:
            self._httpd, self.thread = start_http_server(self.port, self.address, registry)
        except OSError as exc:
            raise OSError(exc.errno, f"metrics endpoint {self.address}:{self.port}: "
                          f"{exc.strerror}") from None
        self.port = int(self._httpd.server_port)
        return self

    @property
    def url(self) -> str:
        host = f"[{self.address}]" if ":" in self.address else self.address
        return f"http://{host}:{self.port}/metrics"

    def stop(self) -> None:
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None
        if self.thread is not None:
            self.thread.join(2.0)
            self.thread = None


__all__ = ["JITTER_BUCKETS_S", "MetricsServer"]
