"""The live view and the metrics endpoint (issue 15) against the virtual
robot in lockstep: a Foxglove WebSocket client (the `websockets` package;
subprotocol foxglove.sdk.v1, the successor of foxglove.websocket.v1)
subscribes to live channels and receives messages of the advertised schema;
the server is read-only; the Prometheus endpoint answers with the expected
series. Both on 127.0.0.1, on ports the kernel picks."""

from __future__ import annotations

import json
import struct
import time
import urllib.request
from pathlib import Path

import pytest

from hil.lockstep import lockstep_rig
from slipd.safety import State

pytest.importorskip("foxglove")
pytest.importorskip("prometheus_client")
from prometheus_client.parser import text_string_to_metric_families  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
SECTIONS = {"telemetry": {"live": True, "live_port": 0, "live_decimation": 10,
                          "metrics": True, "metrics_port": 0}}


def _json_frames(ws, want: set[str], timeout_s: float = 5.0) -> dict[str, dict]:
    got: dict[str, dict] = {}
    deadline = time.monotonic() + timeout_s
    while not want <= set(got) and time.monotonic() < deadline:
        msg = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
        if isinstance(msg, str):
            doc = json.loads(msg)
            got.setdefault(doc["op"], doc)
    return got


def test_live_view_streams_channels_and_is_read_only():
    with lockstep_rig("floor-a", sections=SECTIONS) as ls:
        live = ls.sup.live
        assert live is not None and live.url.startswith("ws://127.0.0.1:")
        ls.wait_ready()
        # proxy=None: straight to loopback whatever the environment says.
        # foxglove-sdk 0.30's server speaks the protocol's current name,
        # foxglove.sdk.v1 (what Foxglove asks for); foxglove.websocket.v1 is
        # its predecessor, offered second as a client of either would.
        # close_timeout: the SDK does not answer a close frame; do not wait 10 s for it.
        with connect(live.url, subprotocols=SUBPROTOCOLS, proxy=None, open_timeout=10,
                     close_timeout=0.5) as ws:
            assert ws.subprotocol in SUBPROTOCOLS
            first = _json_frames(ws, {"serverInfo", "advertise"})
            info = first["serverInfo"]
            # Read-only: nothing advertised that lets a client publish, set
            # parameters or call services.
            assert not {"clientPublish", "parameters", "parametersSubscribe", "services",
                        "connectionGraph", "assets"} & set(info.get("capabilities", []))
            chans = {c["topic"]: c for c in first["advertise"]["channels"]}
            assert {"/slipd/wheels", "/slipd/torque", "/slipd/traction", "/slipd/pose",
                    "/tf", "/slipd/events"} <= set(chans)
            assert chans["/slipd/pose"]["schemaName"] == "foxglove.PoseInFrame"
            assert chans["/slipd/wheels"]["encoding"] == "json"
            subs = {1: "/slipd/wheels", 2: "/slipd/pose", 3: "/slipd/traction"}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": chans[t]["id"]} for i, t in subs.items()]}))
            # A client trying to publish is not served (no clientPublish).
            ws.send(json.dumps({"op": "advertise", "channels": [
                {"id": 7, "topic": "/cmd", "encoding": "json", "schemaName": "x"}]}))
            ls.sup.start({"type": "line", "length_m": 2.0})
            received: dict[int, list[dict]] = {i: [] for i in subs}
            deadline = time.monotonic() + 20.0
            while min(len(v) for v in received.values()) < 5 and time.monotonic() < deadline:
                ls.step(20)  # the daemon drives the robot in lockstep
                try:
                    msg = ws.recv(timeout=0.05)
                except TimeoutError:
                    continue
                if isinstance(msg, bytes) and msg[0] == 0x01:  # Message Data
                    sub_id, _stamp = struct.unpack_from("<IQ", msg, 1)
                    received[sub_id].append(json.loads(msg[13:]))
            assert min(len(v) for v in received.values()) >= 5, \
                {k: len(v) for k, v in received.items()}
            w = received[1][-1]
            assert {"t_s", "nu_l_mps", "nu_r_mps", "slip_l", "slip_r"} <= set(w)
            p = received[2][-1]
            assert p["frame_id"] == "world" and {"position", "orientation"} <= set(p["pose"])
            assert {"mu_hat_l", "mu_hat_r"} <= set(received[3][-1])
            # Decimation 10: consecutive wheel messages are 10 cycles apart.
            ts = [m["t_s"] for m in received[1]]
            assert all(abs((b - a) - 0.01) < 1e-9 for a, b in zip(ts, ts[1:], strict=False))
            assert ls.sup.state is State.RUNNING  # the client changed nothing


def _scrape(url: str) -> dict[str, object]:
    # No proxy: loopback only.
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    with opener.open(url, timeout=10) as r:
        assert r.status == 200
        text = r.read().decode()
    return {f.name: f for f in text_string_to_metric_families(text)}


def test_metrics_endpoint_answers_with_the_expected_series():
    with lockstep_rig("floor-a", sections=SECTIONS) as ls:
        m = ls.sup.metrics
        assert m is not None and m.url.startswith("http://127.0.0.1:")
        from slipd.ctl import status_lines

        tele = [ln for ln in status_lines(ls.sup.status()) if ln.startswith("telemetry")]
        assert tele and f"metrics {m.url}" in tele[0], tele   # slipctl status shows where
        ls.wait_ready()
        ls.sup.start({"type": "line", "length_m": 2.0})
        ls.run_for(0.5)
        fam = _scrape(m.url)
        for name in ("slipd_loop_period_jitter_seconds", "slipd_loop_overruns",
                     "slipd_state", "slipd_faults", "slipd_drive_bus_voltage_volts",
                     "slipd_drive_fet_temperature_celsius", "slipd_can_errors",
                     "slipd_mu_hat", "slipd_weights_norm", "slipd_loop_cycles"):
            assert name in fam, (name, sorted(fam))
        states = {s.labels["state"]: s.value for s in fam["slipd_state"].samples}
        assert states["running"] == 1.0 and sum(states.values()) == 1.0
        hist = {s.name: s for s in fam["slipd_loop_period_jitter_seconds"].samples
                if s.name.endswith("_count")}
        # Every recorded cycle but the first has a period; in lockstep each
        # is exactly the nominal one (no jitter).
        n = ls.sup.recorder.written
        assert hist["slipd_loop_period_jitter_seconds_count"].value == n - 1
        first_bucket = [s for s in fam["slipd_loop_period_jitter_seconds"].samples
                        if s.labels.get("le") == "1e-05"][0]
        assert first_bucket.value == n - 1
        volts = {s.labels["drive"]: s.value for s in fam["slipd_drive_bus_voltage_volts"].samples}
        assert set(volts) == {"left", "right"}
        ls.robot.force_drive_error(1, "DRV_FAULT")
        ls.run_until(lambda: ls.sup.state is State.FAULT, 1.0, "the fault")
        ls.step(60)  # housekeeping counts it
        fam = _scrape(m.url)
        faults = {(s.labels["code"], s.labels["name"]): s.value
                  for s in fam["slipd_faults"].samples if s.name == "slipd_faults_total"}
        assert faults == {("22", "DRIVE_ERROR"): 1.0}
        # Only GET is served; the endpoint changes nothing.
        req = urllib.request.Request(m.url, data=b"x", method="POST")
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.build_opener(urllib.request.ProxyHandler({})).open(req, timeout=10)


def test_remote_binding_needs_the_setting_and_warns(monkeypatch, caplog):
    from slipd.telemetry import metrics_server

    seen = {}

    def fake_start(port, addr, registry):  # no socket: nothing leaves the machine
        seen["addr"] = addr

        class Httpd:
            server_port = port

            def shutdown(self):
                pass

            def server_close(self):
                pass
        return Httpd(), None

    import prometheus_client
    monkeypatch.setattr(prometheus_client, "start_http_server", fake_start)
    srv = metrics_server.MetricsServer(object(), "192.0.2.7", 9999).start()
    assert seen["addr"] == "192.0.2.7"
    assert any("reachable from other machines" in r.message for r in caplog.records)
    srv.stop()


def test_shipped_layout_is_the_built_one_and_names_real_fields():
    from slipd.telemetry import channels as ch
    from slipd.telemetry.layout import build_layout, shipped_layout

    doc = shipped_layout()  # from the installed package
    assert doc == build_layout()
    fields = {t.name: set(t.fields) | {"t_s"} for t in ch.TOPICS}
    found: list[str] = []

    def walk(node):
        if isinstance(node, dict):
            for k, v in node.items():
                if k in ("value", "xValuePath") and isinstance(v, str) and "." in v:
                    found.append(v)
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(doc)
    assert len(found) >= 14
    for path in found:
        topic, field = path.split(".", 1)
        assert field in fields[topic], path
    titles = json.dumps(doc)
    for panel in ("speed", "torque", "slip", "mu_hat", "path (y against x)", "/slipd/pose",
                  "/slipd/reference/pose"):
        assert panel in titles, panel


# What Foxglove apps offer in their handshake: a current app (2.x, the
# desktop app and app.foxglove.dev) the SDK's subprotocol names, newest
# first, and the old ws-protocol name last for servers that speak only it.
# A client that offers only foxglove.websocket.v1 (Foxglove Studio 1.x,
# Lichtblick before its foxglove.sdk.v1 support) is refused by the SDK's
# server with HTTP 400.
@pytest.mark.parametrize(("offer", "chosen"), [
    (["foxglove.sdk.v1.1", "foxglove.sdk.v1", "foxglove.websocket.v1"], "foxglove.sdk.v1.1"),
    (["foxglove.sdk.v1", "foxglove.websocket.v1"], "foxglove.sdk.v1"),
])
def test_the_handshake_foxglove_apps_make(offer, chosen):
    from websockets.exceptions import InvalidStatus

    with lockstep_rig("floor-a", sections=SECTIONS) as ls:
        url = ls.sup.live.url
        with connect(url, subprotocols=offer, proxy=None, open_timeout=10,
                     close_timeout=0.5) as ws:
            assert ws.subprotocol == chosen
            got = _json_frames(ws, {"serverInfo", "advertise"})
            assert got["serverInfo"]["name"]
            assert "/slipd/pose" in {c["topic"] for c in got["advertise"]["channels"]}
        with pytest.raises(InvalidStatus) as refused:
            connect(url, subprotocols=["foxglove.websocket.v1"], proxy=None, open_timeout=10,
                    close_timeout=0.5)
        assert refused.value.response.status_code == 400
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    # the README says which apps connect and which are refused
    assert "offers `foxglove.sdk.v1`" in readme and "only `foxglove.websocket.v1`" in readme
