"""The live view (``[telemetry] live``; needs foxglove-sdk, the
``[telemetry]`` extra): a Foxglove WebSocket server (subprotocol
``foxglove.sdk.v1.1`` or ``foxglove.sdk.v1``, the successors of
``foxglove.websocket.v1``, which foxglove-sdk 0.30 no longer accepts: a
current Foxglove app offers them, a client offering only the old name gets
HTTP 400) on 127.0.0.1:8765 by default, publishing the
recordings' topics (slipd.telemetry.channels) at every
``live_decimation``-th loop cycle.

Costs the loop nothing it would notice: a thread of its own wakes every
POLL_S, copies the rows the loop recorded since its last visit out of the
flight recorder's ring buffer, keeps every Nth (by the row's cycle number,
so the rate does not depend on when it woke) and hands them to the SDK,
whose server runs on threads of its own (native code). Handing a message to
the SDK costs ~30 us of this thread (bench/loop.py --telemetry-ab: 4-8 %
of a core with all 15 topics subscribed at 100 Hz), none of the loop
thread's; the thread yields the GIL after each message.
Nothing is encoded for a topic no client subscribes to.

Read-only: the server advertises no capability (no client publishing, no
parameters, no services), so a client can subscribe and nothing else.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from slipd.telemetry import channels as ch
from slipd.telemetry import is_loopback

log = logging.getLogger("slipd.telemetry")

def _yield_gil() -> None:
    """Let a waiting loop thread have the GIL now rather than at the end of
    the switch interval: time.sleep(0) releases it (~1 us). Without it the
    loop, woken for its deadline while this thread encodes, waits up to
    loop.switch_interval_s and misses the deadline (bench/loop.py
    --telemetry-ab: misses 0.4 % -> 4.3 %)."""
    time.sleep(0)


POLL_S = 0.05  # 20 wake-ups a second: 5 rows per wake-up at 100 Hz


class LiveServer:
    def __init__(self, sup: Any, address: str = "127.0.0.1", port: int = 8765,
                 decimation: int = 10, *, time_offset_s: float = 0.0,
                 poll_s: float = POLL_S) -> None:
        if decimation < 1:
            raise ValueError(f"decimation {decimation} must be >= 1")
        self.sup, self.address, self.port = sup, address, int(port)
        self.decimation = int(decimation)
        self.time_offset_s = float(time_offset_s)
        self.poll_s = float(poll_s)
        self.thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._server: Any | None = None
        self._cursor = 0
        self._last_state: float | None = None
        self.published = 0  # rows handed to the server (tests, status)

    def start(self) -> LiveServer:
        try:
            import foxglove
        except ImportError:
            raise RuntimeError("telemetry.live needs foxglove-sdk: "
                               "pip install 'slipd[telemetry]'") from None
        rec = self.sup.recorder
        if rec is None:
            raise RuntimeError("the live view needs the supervisor's flight recorder")
        if not is_loopback(self.address):
            log.warning("live view on %s:%d is reachable from other machines "
                        "(telemetry.allow_remote); it is not authenticated",
                        self.address, self.port)
        # A context of our own: the channels reach this server only.
        self._ctx = foxglove.Context()
        self._fields = tuple(rec.fields)
        self._col = {f: i for i, f in enumerate(self._fields)}

        def channel(topic: str, name: str, schema: dict[str, Any]) -> Any:
            return foxglove.Channel(topic, schema=foxglove.Schema(
                name=name, encoding=ch.JSON_SCHEMA, data=ch.schema_bytes(schema)),
                message_encoding=ch.JSON, context=self._ctx)

        self._plain = [(t, channel(t.name, t.schema_name, ch.topic_schema(t)))
                       for t in ch.topics_for([f for f in self._fields if f != "t_s"])]
        self._derived = [(name, src, channel(topic, name, ch.FOXGLOVE_SCHEMAS[name]))
                         for topic, name, src in ch.FOXGLOVE_TOPICS
                         if all(f in self._col for f in src)]
        self._events = channel(ch.EVENTS_TOPIC, "foxglove.Log",
                               ch.FOXGLOVE_SCHEMAS["foxglove.Log"])
        try:
            self._server = foxglove.start_server(
                name="slipd", host=self.address, port=self.port, capabilities=[],
                context=self._ctx)
        except Exception as exc:  # the SDK raises its own on a port in use
            raise OSError(f"live view {self.address}:{self.port}: "
                          f"{' '.join(str(exc).split())}") from None
        self.port = int(self._server.port)
        self._cursor = rec.written  # live: from now on
        self.thread = threading.Thread(target=self._serve, name="slipd-live", daemon=True)
        self.thread.start()
        return self

    @property
    def url(self) -> str:
        host = f"[{self.address}]" if ":" in self.address else self.address
        return f"ws://{host}:{self.port}"

    def _serve(self) -> None:
        while not self._stop.wait(self.poll_s):
            try:
                self.publish_once()
            except Exception:  # noqa: BLE001 - the live view must not die of a bad row
                log.exception("live view: publishing failed")

    def publish_once(self) -> int:
        """Publish what the loop recorded since the last call; returns the
        number of rows published."""
        rec = self.sup.recorder
        first, rows = rec.rows_since(self._cursor)
        self._cursor = first + rows.shape[0]
        if rows.shape[0] == 0:
            return 0
        self._state_events(rows)
        keep = (np.arange(first, first + rows.shape[0]) % self.decimation) == 0
        rows = rows[keep]
        if rows.shape[0] == 0:
            return 0
        cols = {f: rows[:, i] for i, f in enumerate(self._fields)}
        ns = ch.stamps_ns(cols["t_s"], self.time_offset_s).tolist()
        for topic, chan in self._plain:
            if chan.has_sinks():
                for t, msg in zip(ns, ch.encode_topic(topic, cols), strict=True):
                    chan.log(msg, log_time=t)
                    _yield_gil()
        for name, src, chan in self._derived:
            if chan.has_sinks():
                arr = np.asarray(ns, dtype=np.int64)
                for t, msg in zip(ns, ch.encode_foxglove(name, cols, src, arr), strict=True):
                    chan.log(msg, log_time=t)
                    _yield_gil()
        self.published += rows.shape[0]
        return int(rows.shape[0])

    def _state_events(self, rows: np.ndarray) -> None:
        """State changes (every row looked at, not only the published ones)."""
        i_state = self._col.get("state_code")
        if i_state is None:
            return
        codes = rows[:, i_state]
        t = rows[:, self._col["t_s"]]
        if self._last_state is not None:
            codes = np.concatenate(([self._last_state], codes))
            t = np.concatenate(([t[0]], t))
        self._last_state = float(codes[-1])
        events = ch.state_events(t, codes)
        if self._last_state is not None and events and len(codes) > rows.shape[0]:
            events = events[1:]  # the first is the state we already had
        for i, msg in events:
            stamp = int(ch.stamps_ns(t[i:i + 1], self.time_offset_s)[0])
            self._events.log(ch.encode_log(stamp, ch.event_level(msg), msg), log_time=stamp)

    def stop(self) -> None:
        self._stop.set()
        if self.thread is not None:
            self.thread.join(2.0)
            self.thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None


__all__ = ["POLL_S", "LiveServer"]
