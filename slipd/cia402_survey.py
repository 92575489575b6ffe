"""`slipd drives` for CiA 402 nodes: what each configured node says over
SDO about what slipd relies on, read only.

Per node: device type 0x1000 (profile 402), identity 0x1018, producer
heartbeat 0x1017, DC link circuit voltage 0x6079; per axis: supported drive
modes 0x6502 (a torque mode: cyclic synchronous 10 or profile 4), modes of
operation display 0x6061,
max torque 0x6072, rated torque 0x6076, the stop reactions 0x605A/0x605E,
the SI unit velocity 0x60A9 against ``[drives] velocity_unit``;
the PDO mapping slipd uses (RPDO 1/2 0x1600.., TPDO 1-4 0x1A00..) as the
node holds it now. Nothing is written: slipd configures CiA 402 nodes
itself at start-up (firmware_io.cia402.client).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import can

from firmware_io.cia402 import codec
from firmware_io.cia402.client import DC_LINK_MAX_MV
from firmware_io.cia402.codec import axis_index
from firmware_io.cia402.network import Cia402Network
from firmware_io.cia402.od import DC_LINK, SHIPPED_EDS, EdsError, load_od, pdo_numbers
from slipd.config import Config


@dataclass
class NodeReport:
    node_id: int
    axes: tuple[int, ...]
    ok: bool = True
    facts: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def _mapping(node: object, index: int) -> str:
    sdo = node.sdo  # type: ignore[attr-defined]
    n = int(sdo[index][0].raw)
    entries = []
    for s in range(1, n + 1):
        e = int(sdo[index][s].raw)
        entries.append(f"0x{e >> 16:04X}:{(e >> 8) & 0xFF:02X}/{e & 0xFF}")
    return ", ".join(entries) or "empty"


def _velocity_unit(node: object, od: object, ax: int, want: str, rep: NodeReport,
                   tag: str) -> None:
    """What 0x60A9 says about 0x606C's unit, and whether ``want`` agrees
    (the same judgement as Cia402Axis configuration, read only)."""
    from canopen.sdo.exceptions import SdoAbortedError

    idx = axis_index(0x60A9, ax)
    if idx not in od:  # type: ignore[operator]
        rep.facts.append(f"{tag}no SI unit velocity 0x{idx:04X} in the EDS (velocity_unit = "
                         f"{want})")
        if want == "from_drive":
            rep.problems.append(f"{tag}velocity_unit = from_drive needs 0x{idx:04X}")
        return
    try:
        code = int(node.sdo[idx].raw)  # type: ignore[attr-defined]
    except SdoAbortedError as exc:
        rep.facts.append(f"{tag}SI unit velocity 0x{idx:04X}: {codec.describe_abort(exc.code)}")
        if want == "from_drive":
            rep.problems.append(f"{tag}velocity_unit = from_drive needs 0x{idx:04X}")
        return
    name = codec.velocity_unit_name(code)
    rep.facts.append(f"{tag}SI unit velocity 0x{idx:04X} {codec.describe_si_unit(code)} "
                     f"(velocity_unit = {want})")
    if name is None and want == "from_drive":
        rep.problems.append(f"{tag}0x{idx:04X} {codec.describe_si_unit(code)} is not a velocity "
                            "unit slipd knows; set velocity_unit")
    elif name is not None and want not in ("from_drive", name):
        rep.problems.append(f"{tag}velocity 0x606C is in {name} (0x{idx:04X}), velocity_unit "
                            f"says {want}")


def survey_cia402(bus: can.BusABC, cfg: Config, *, clock: Callable[[], float],
                  deliver: Callable[[], None] | None = None,
                  listener_sink: Callable[[object], None] | None = None) -> list[NodeReport]:
    """Read every configured node. ``deliver`` (lockstep tests) pumps the
    frames for each SDO answer; without it canopen waits on the wall clock
    for frames a Notifier delivers (``listener_sink`` gets canopen's
    listener to attach to one)."""
    from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

    d = cfg.drives
    net = Cia402Network(bus, clock=clock, sync_producer=False, heartbeat_period_s=0.0,
                        deliver=deliver)
    if listener_sink is not None:
        listener_sink(net.listener)
    axes: dict[int, list[int]] = {}
    for nid, ax in ((d.left_node_id, d.left_axis), (d.right_node_id, d.right_axis)):
        axes.setdefault(nid, []).append(ax)
    eds = {d.left_node_id: d.left_eds_file, d.right_node_id: d.right_eds_file}
    reports = []
    for nid, axs in axes.items():
        rep = NodeReport(nid, tuple(axs))
        reports.append(rep)
        try:
            od = load_od(eds[nid] or SHIPPED_EDS[2 if max(axs) > 0 else 1], nid)
        except EdsError as exc:
            rep.ok = False
            rep.problems.append(str(exc))
            continue
        node = net.node(nid, od)
        try:
            dev = int(node.sdo[0x1000].raw)
            rep.facts.append(f"device type 0x{dev:08X} (profile {dev & 0xFFFF})")
            if dev & 0xFFFF != 402:
                rep.problems.append(f"device type 0x{dev:08X} is not a CiA 402 drive")
            if 0x1018 in od:
                vendor, product = int(node.sdo[0x1018][1].raw), int(node.sdo[0x1018][2].raw)
                rep.facts.append(f"identity vendor 0x{vendor:08X} product 0x{product:08X}")
            hb = int(node.sdo[0x1017].raw)
            rep.facts.append(f"producer heartbeat 0x1017 {hb} ms")
            if hb == 0 or hb * 1e-3 >= d.heartbeat_timeout_s:
                rep.facts.append(f"  (slipd sets it to {d.drive_heartbeat_period_s * 1e3:.0f} ms "
                                 "at start-up)")
            if DC_LINK in od:
                try:
                    mv = int(node.sdo[DC_LINK].raw)
                    rep.facts.append(f"DC link circuit voltage 0x6079 {mv} mV")
                    if mv > DC_LINK_MAX_MV:
                        rep.problems.append(f"0x6079 reads {mv} mV: not a voltage")
                except SdoAbortedError as exc:
                    rep.facts.append(f"DC link circuit voltage 0x6079: "
                                     f"{codec.describe_abort(exc.code)}")
            else:
                rep.facts.append("no DC link circuit voltage 0x6079 in the EDS")
            for ax in axs:
                tag = f"axis {ax}: "
                modes = int(node.sdo[axis_index(0x6502, ax)].raw)
                names = ", ".join(m.name.lower() for m in codec.supported_modes(modes))
                rep.facts.append(f"{tag}supported drive modes 0x{modes:08X} ({names or 'none'})")
                mode = codec.torque_mode(modes)
                if mode is None:
                    rep.problems.append(f"{tag}offers no torque mode (needs 10 or 4)")
                else:
                    rep.facts.append(f"{tag}slipd would use {mode.name.lower()} ({int(mode)})")
                rep.facts.append(f"{tag}mode display 0x6061 "
                                 f"{int(node.sdo[axis_index(0x6061, ax)].raw)}, max torque "
                                 f"0x6072 {int(node.sdo[axis_index(0x6072, ax)].raw)} per mille "
                                 f"of rated 0x6076 "
                                 f"{int(node.sdo[axis_index(0x6076, ax)].raw)} mN m")
                for index, what in ((0x605A, "quick stop option"),
                                    (0x605E, "fault reaction option")):
                    if axis_index(index, ax) in od:
                        rep.facts.append(f"{tag}{what} 0x{index:04X} "
                                         f"{int(node.sdo[axis_index(index, ax)].raw)}")
                _velocity_unit(node, od, ax, d.velocity_unit, rep, tag)
                rno, tnos = pdo_numbers(ax)
                rep.facts.append(f"{tag}RPDO {rno} mapping {_mapping(node, 0x1600 + rno - 1)}")
                for t in tnos:
                    rep.facts.append(f"{tag}TPDO {t} mapping {_mapping(node, 0x1A00 + t - 1)}")
        except SdoAbortedError as exc:
            rep.problems.append(codec.describe_abort(exc.code))
        except SdoCommunicationError:
            rep.problems.append("does not answer SDO (not on the bus, wrong node id or bitrate)")
        rep.ok = not rep.problems
    net.close()
    return reports


def render_cia402(reports: list[NodeReport]) -> str:
    lines = []
    for r in reports:
        axes = ",".join(map(str, r.axes))
        lines.append(f"CiA 402 node {r.node_id} (axes {axes}): {'ok' if r.ok else 'PROBLEM'}")
        lines += [f"  {f}" for f in r.facts]
        lines += [f"  ! {p}" for p in r.problems]
    return "\n".join(lines)


__all__ = ["NodeReport", "render_cia402", "survey_cia402"]
