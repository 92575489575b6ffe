"""`slipd systemd-dropin [--config FILE] [--directory DIR | --print]`: the
unit's device dependency on the CAN interface the configuration names
(``[can] channel``): a drop-in ``10-can.conf`` with ``BindsTo=`` and
``After=`` on ``sys-subsystem-net-devices-<channel>.device``, written to
/etc/systemd/system/slipd.service.d/ (then ``systemctl daemon-reload``).
Run it again after changing the channel. A bus that is not a SocketCAN
network interface (python-can's virtual, pcan, serial adapters) gets none."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_DIRECTORY = "/etc/systemd/system/slipd.service.d"
DROPIN_NAME = "10-can.conf"


def escape_unit_name(text: str) -> str:
    """systemd's escaping of a name inside a unit name (systemd-escape(1)):
    ASCII letters, digits, ':', '_' and '.' (not leading) stay, '/' becomes
    '-', every other byte \\xNN."""
    out = []
    for i, b in enumerate(text.encode()):
        c = chr(b)
        if c == "/":
            out.append("-")
        elif (c.isascii() and c.isalnum()) or c in ":_" or (c == "." and i > 0):
            out.append(c)
        else:
            out.append(f"\\x{b:02x}")
    return "".join(out)


def device_unit(channel: str) -> str:
    return f"sys-subsystem-net-devices-{escape_unit_name(channel)}.device"


def dropin_text(channel: str, source: str) -> str:
    dev = device_unit(channel)
    return (f"# Written by `slipd systemd-dropin` from [can] channel = {channel!r} in {source};\n"
            "# run it again after changing the channel, then systemctl daemon-reload.\n"
            "[Unit]\n"
            f"BindsTo={dev}\n"
            f"After={dev}\n")


def run(args: argparse.Namespace) -> int:
    from slipd import config as config_mod

    try:
        cfg = config_mod.load(args.config)
        can = cfg.can_bus_config()
    except config_mod.ConfigError as exc:
        print(f"slipd systemd-dropin: {exc}", file=sys.stderr)
        return 2
    if can["interface"] != "socketcan":
        print(f"slipd systemd-dropin: [can] interface = {can['interface']!r} is not a "
              "SocketCAN network interface; the unit needs no device dependency")
        return 0
    text = dropin_text(str(can["channel"]), cfg.source)
    if args.print:
        sys.stdout.write(text)
        return 0
    d = Path(args.directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
        (d / DROPIN_NAME).write_text(text)
    except OSError as exc:
        print(f"slipd systemd-dropin: cannot write {d / DROPIN_NAME}: {exc.strerror}",
              file=sys.stderr)
        return 1
    print(f"wrote {d / DROPIN_NAME}: slipd.service binds to {device_unit(str(can['channel']))}; "
          "now systemctl daemon-reload")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from slipd.config import DEFAULT_CONFIG_PATH

    p = sub.add_parser("systemd-dropin", help="write the unit's dependency on the CAN "
                       "interface of [can] channel", description=__doc__)
    p.add_argument("--config", default=DEFAULT_CONFIG_PATH, metavar="FILE",
                   help="the daemon's configuration (default %(default)s)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--directory", default=DEFAULT_DIRECTORY, metavar="DIR",
                       help="where the drop-in goes (default %(default)s)")
    where.add_argument("--print", action="store_true", help="print it instead")
    p.set_defaults(func=run)
