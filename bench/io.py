"""Device I/O benchmark: CAN Simple codec, WIT parser, and CAN bus load.

Usage::

    python bench/io.py [--seconds 1.0] [--bitrate 1000000] [--json FILE]

* CAN codec: encode, decode, and encode+decode of a realistic frame mix
  (Set_Input_Torque, Get_Encoder_Estimates, Heartbeat, Set_Input_Vel), in
  messages per second, single thread.
* WIT parser: a stream of 0x51/0x52/0x53 bursts fed in 64-byte reads (a
  typical serial read) and in one large buffer, in bytes/s and packets/s.
* Bus load of the traffic slipd generates at 1 kHz control with two ODrive
  axes: per axis Set_Input_Torque at 1 kHz, encoder estimates at 1 kHz and
  heartbeat at 10 Hz. Frame sizes are standard 11-bit data frames with
  worst-case bit stuffing, ``8n + 47 + floor((34 + 8n - 1) / 4)`` bits
  (including the 3-bit intermission); the unstuffed ``8n + 47`` is shown
  for comparison.
* ``--cia402``: the CiA 402 traffic slipd sets up with two single-axis
  nodes (SYNC, one RPDO and two TPDOs per axis, heartbeats), computed
  (firmware_io.cia402.busload) and measured: every frame on the bus of a
  lockstep rig driving the virtual CiA 402 nodes for ``--seconds`` of
  simulated time, counted by a listening bus, at 1 kHz and 500 Hz.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script from a source checkout
    # Appended, not prepended: an installed slipd/firmware_io must win, or the
    # source tree (which has no compiled core) shadows it for everything after.
    sys.path.append(str(Path(__file__).resolve().parents[1]))

from firmware_io.bus import can_frame_bits  # noqa: E402
from firmware_io.imu import wit  # noqa: E402
from firmware_io.odrive import codec  # noqa: E402

CONTROL_HZ = 1000.0
AXES = 2


def _rate(fn, seconds: float, batch: int) -> tuple[float, int]:
    """Run ``fn()`` (which handles ``batch`` items) repeatedly for ~seconds."""
    fn()  # warm up
    n = 0
    t0 = time.perf_counter()
    deadline = t0 + seconds
    while True:
        fn()
        n += batch
        now = time.perf_counter()
        if now >= deadline:
            return n / (now - t0), n


def bench_can_codec(seconds: float) -> dict[str, float]:
    frames = [
        codec.SetInputTorque(0, 0.125),
        codec.SetInputTorque(1, -0.25),
        codec.EncoderEstimates(0, 12.5, 3.25),
        codec.EncoderEstimates(1, -7.0, -1.5),
        codec.Heartbeat(0, 0, codec.AxisState.CLOSED_LOOP_CONTROL, codec.ProcedureResult.BUSY),
        codec.SetInputVel(1, -2.5, 0.25),
    ]
    wire = [f.encode() for f in frames]
    decode = codec.decode

    def enc() -> None:
        for f in frames:
            f.encode()

    def dec() -> None:
        for arb_id, data in wire:
            decode(arb_id, data)

    def both() -> None:
        for f in frames:
            arb_id, data = f.encode()
            decode(arb_id, data)

    per = len(frames)
    encode_rate, _ = _rate(enc, seconds / 3, per)
    decode_rate, _ = _rate(dec, seconds / 3, per)
    both_rate, _ = _rate(both, seconds / 3, per)
    return {
        "encode_msgs_per_s": encode_rate,
        "decode_msgs_per_s": decode_rate,
        "encode_decode_msgs_per_s": both_rate,
    }


def bench_wit_parser(seconds: float, chunk: int = 64) -> dict[str, float]:
    bursts = []
    for i in range(1000):
        bursts.append(wit.WitAccel.from_si((0.01 * i, 0.0, 9.81)).encode())
        bursts.append(wit.WitGyro.from_si((0.0, 0.0, 0.001 * i)).encode())
        bursts.append(wit.WitAngle.from_si(0.0, 0.0, 0.002 * i).encode())
    stream = b"".join(bursts)
    packets_in_stream = len(bursts)
    pieces = [stream[i : i + chunk] for i in range(0, len(stream), chunk)]

    def chunked() -> None:
        p = wit.WitParser()
        got = 0
        for piece in pieces:
            got += len(p.feed(piece))
        assert got == packets_in_stream

    def whole() -> None:
        p = wit.WitParser()
        assert len(p.feed(stream)) == packets_in_stream

    chunk_rate, _ = _rate(chunked, seconds / 2, len(stream))
    whole_rate, _ = _rate(whole, seconds / 2, len(stream))
    return {
        "chunk_bytes": chunk,
        "bytes_per_s_chunked": chunk_rate,
        "packets_per_s_chunked": chunk_rate / wit.PACKET_LEN,
        "bytes_per_s_single_buffer": whole_rate,
        "packets_per_s_single_buffer": whole_rate / wit.PACKET_LEN,
    }


def bus_load(bitrate: int = 1_000_000, control_hz: float = CONTROL_HZ, axes: int = AXES) -> dict:
    traffic = [
        ("Set_Input_Torque", codec.SetInputTorque.payload_length(), control_hz),
        ("Get_Encoder_Estimates", codec.EncoderEstimates.payload_length(), control_hz),
        ("Heartbeat", codec.Heartbeat.payload_length(), 10.0),
    ]
    rows = []
    total = total_nominal = 0.0
    for name, n, hz in traffic:
        bits = can_frame_bits(n)
        nominal = can_frame_bits(n, stuffing=False)
        bps = bits * hz * axes
        rows.append(
            {
                "message": name,
                "data_bytes": n,
                "frame_bits_worst_case": bits,
                "frame_bits_unstuffed": nominal,
                "rate_hz_per_axis": hz,
                "axes": axes,
                "bits_per_s": bps,
                "percent": 100.0 * bps / bitrate,
            }
        )
        total += bps
        total_nominal += nominal * hz * axes
    return {
        "bitrate": bitrate,
        "control_hz": control_hz,
        "axes": axes,
        "rows": rows,
        "total_bits_per_s": total,
        "percent": 100.0 * total / bitrate,
        "total_bits_per_s_unstuffed": total_nominal,
        "percent_unstuffed": 100.0 * total_nominal / bitrate,
        "frames_per_s": sum(r["rate_hz_per_axis"] for r in rows) * axes,
    }


def cia402_bus_load(rate_hz: float, bitrate: int, seconds: float) -> dict:
    """Computed and measured bus share of the CiA 402 traffic at ``rate_hz``."""
    import can

    from firmware_io.cia402.busload import cyclic_load, dc_link_every, measured_load
    from hil.lockstep import lockstep_rig
    from slipd.config import DrivesConfig
    from slipd.safety import State

    # with the two nodes' DC link TPDOs (one per [drives] health_poll_period_s)
    computed = cyclic_load(rate_hz, bitrate, dc_link_tpdo_nodes=2,
                           dc_link_every=max(1, dc_link_every(
                               DrivesConfig().health_poll_period_s, rate_hz)))
    with lockstep_rig("floor-a", protocol="cia402", sections={"loop": {"rate_hz": rate_hz}},
                      robot_kwargs={"rate_hz": rate_hz}) as ls:
        ls.wait_ready()
        ls.sup.start({"type": "line", "length_m": 20.0, "v_max_mps": 0.5})
        ls.wait_state(State.RUNNING)
        ls.run_for(0.05)
        tap = can.Bus(interface="virtual", channel=ls.sup.cfg.can.channel)
        try:
            frames: list[tuple[int, int]] = []
            step = max(1, int(round(0.01 * rate_hz)))
            for _ in range(int(round(seconds * rate_hz / step))):
                ls.step(step)
                while (m := tap.recv(0.0)) is not None:
                    frames.append((m.arbitration_id, len(m.data)))
        finally:
            tap.shutdown()
    measured = measured_load(frames, seconds, bitrate)
    kinds: dict[str, int] = {}
    for cob, _ in frames:
        kind = ("SYNC" if cob == 0x080 else "heartbeat" if cob >= 0x700 else
                "RPDO" if cob >> 7 in (4, 6, 8, 10) else "TPDO" if cob >> 7 in (3, 5, 7, 9)
                else "other")
        kinds[kind] = kinds.get(kind, 0) + 1
    return {"rate_hz": rate_hz, "bitrate": bitrate, "seconds": seconds,
            "computed_percent": 100 * computed.worst,
            "computed_percent_unstuffed": 100 * computed.nominal,
            "measured_percent": 100 * measured.worst,
            "measured_percent_unstuffed": 100 * measured.nominal,
            "frames_per_s": measured.frames_per_s,
            "frames_per_s_by_kind": {k: v / seconds for k, v in sorted(kinds.items())}}


def format_cia402(rows: list[dict]) -> str:
    out = ["", "CiA 402 bus load, two single-axis nodes (worst-case stuffing; unstuffed)"]
    for r in rows:
        kinds = ", ".join(f"{k} {v:,.0f}/s" for k, v in r["frames_per_s_by_kind"].items())
        out.append(f"  {r['rate_hz']:>6.0f} Hz at {r['bitrate'] / 1e6:g} Mbit/s: computed "
                   f"{r['computed_percent']:.1f}% ({r['computed_percent_unstuffed']:.1f}%), "
                   f"measured {r['measured_percent']:.1f}% "
                   f"({r['measured_percent_unstuffed']:.1f}%); {kinds}")
    return "\n".join(out)


def format_report(results: dict) -> str:
    c, w, b = results["can_codec"], results["wit_parser"], results["bus_load"]
    out = [
        "CAN Simple codec (single thread)",
        f"  encode           {c['encode_msgs_per_s']:>14,.0f} msg/s",
        f"  decode           {c['decode_msgs_per_s']:>14,.0f} msg/s",
        f"  encode+decode    {c['encode_decode_msgs_per_s']:>14,.0f} msg/s",
        "",
        "WIT parser",
        f"  {w['chunk_bytes']}-byte reads   {w['bytes_per_s_chunked']:>14,.0f} B/s"
        f"  {w['packets_per_s_chunked']:>12,.0f} packets/s",
        f"  single buffer    {w['bytes_per_s_single_buffer']:>14,.0f} B/s"
        f"  {w['packets_per_s_single_buffer']:>12,.0f} packets/s",
        "",
        f"CAN bus load at {b['control_hz']:.0f} Hz control, {b['axes']} axes, "
        f"{b['bitrate'] / 1e6:g} Mbit/s (worst-case stuffing)",
        f"  {'message':<22} {'bytes':>5} {'bits':>5} {'Hz/axis':>8} {'bit/s':>10} {'load':>7}",
    ]
    for r in b["rows"]:
        out.append(
            f"  {r['message']:<22} {r['data_bytes']:>5} {r['frame_bits_worst_case']:>5} "
            f"{r['rate_hz_per_axis']:>8.0f} {r['bits_per_s']:>10,.0f} {r['percent']:>6.2f}%"
        )
    out.append(
        f"  {'total':<22} {'':>5} {'':>5} {'':>8} {b['total_bits_per_s']:>10,.0f} "
        f"{b['percent']:>6.2f}%"
    )
    out.append(
        f"  (without stuffing: {b['total_bits_per_s_unstuffed']:,.0f} bit/s = "
        f"{b['percent_unstuffed']:.2f}%; {b['frames_per_s']:,.0f} frames/s)"
    )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="firmware_io throughput and CAN bus load")
    ap.add_argument("--seconds", type=float, default=1.0, help="time per benchmark group")
    ap.add_argument("--bitrate", type=int, default=1_000_000, help="CAN bitrate for the load")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    ap.add_argument("--cia402", action="store_true",
                    help="also measure the CiA 402 traffic on a lockstep rig (1 kHz, 500 Hz)")
    args = ap.parse_args(argv)
    results = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "can_codec": bench_can_codec(args.seconds),
        "wit_parser": bench_wit_parser(args.seconds),
        "bus_load": bus_load(args.bitrate),
    }
    print(format_report(results))
    if args.cia402:
        results["cia402_bus_load"] = [cia402_bus_load(hz, args.bitrate, args.seconds)
                                      for hz in (1000.0, 500.0)]
        print(format_cia402(results["cia402_bus_load"]))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
