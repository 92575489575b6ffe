"""Position fixes over UDP ([position] udp): the datagram's three time
bases (age_s for a sender on another computer, t_realtime_s with
synchronised clocks, t_monotonic_s on this machine), stale and future
stamps refused and counted, and the listener the supervisor starts from the
configuration, on the lockstep rig."""

import socket

import msgpack
import pytest
from polling import wait_until

from slipd import config
from slipd.position_udp import FixRefused, parse_address, parse_fix

NOW, WALL = 1000.0, 1.7e9


@pytest.mark.parametrize("doc,t", [
    ({"x_m": 1.0, "y_m": 2.0, "age_s": 0.1}, NOW - 0.1),
    ({"x_m": 1.0, "y_m": 2.0, "t_realtime_s": WALL - 0.2}, NOW - 0.2),
    ({"x_m": 1.0, "y_m": 2.0, "t_monotonic_s": NOW - 0.3}, NOW - 0.3),
    ({"x_m": 1.0, "y_m": 2.0, "t_realtime_s": WALL + 0.01}, NOW),  # within the offset
])
def test_each_time_base_lands_on_the_daemons_clock(doc, t):
    x, y, got, sigma = parse_fix(doc, NOW, WALL, 0.5, 0.05)
    assert (x, y, sigma) == (1.0, 2.0, None) and got == pytest.approx(t)


@pytest.mark.parametrize("doc,kind", [
    ({"x_m": 1.0, "y_m": 2.0, "age_s": 0.6}, "stale"),
    ({"x_m": 1.0, "y_m": 2.0, "age_s": 1e308}, "stale"),
    ({"x_m": 1.0, "y_m": 2.0, "t_realtime_s": WALL + 0.2}, "future"),
    ({"x_m": 1.0, "y_m": 2.0, "t_realtime_s": -1e308}, "stale"),
    ({"x_m": 1.0, "y_m": 2.0, "age_s": -1.0}, "future"),
    ({"x_m": 1.0, "y_m": 2.0}, "malformed"),
    ({"x_m": 1.0, "y_m": 2.0, "age_s": 0.1, "t_realtime_s": WALL}, "malformed"),
    ({"x_m": "1", "y_m": 2.0, "age_s": 0.1}, "malformed"),
    ({"x_m": 1.0, "y_m": float("nan"), "age_s": 0.1}, "malformed"),
    ([1.0, 2.0], "malformed"),
])
def test_stale_future_and_malformed_fixes_are_refused(doc, kind):
    with pytest.raises(FixRefused) as e:
        parse_fix(doc, NOW, WALL, 0.5, 0.05)
    assert e.value.kind == kind and "\n" not in str(e.value)


def test_the_address_is_loopback_unless_remote_is_allowed():
    assert parse_address("127.0.0.1:7788", False) == ("127.0.0.1", 7788)
    with pytest.raises(ValueError, match="allow_remote"):
        parse_address("192.168.1.2:7788", False)
    assert parse_address("192.168.1.2:7788", True) == ("192.168.1.2", 7788)
    with pytest.raises(config.ConfigError) as e:
        config.from_dict({"position": {"udp": "10.0.0.1:9"}})
    assert e.value.key == "position.udp"


def test_one_address_parser_for_listeners_and_senders():
    # A listener may ask for port 0 (any free one); a sender
    # (slipd virtual-robot --position-fix-udp) needs a real port.
    assert parse_address("127.0.0.1:0") == ("127.0.0.1", 0)
    with pytest.raises(ValueError, match="1..65535"):
        parse_address("127.0.0.1:0", any_port=False)
    assert parse_address("localhost:9000", any_port=False) == ("127.0.0.1", 9000)
    assert parse_address("[::1]:9000", any_port=False) == ("::1", 9000)
    for bad in ("10.0.0.1:9000", "0.0.0.0:9000", "239.1.2.3:9000", "example.com:1", "127.0.0.1",
                "127.0.0.1:65536", "127.0.0.1:x", ":9000"):
        with pytest.raises(ValueError) as e:
            parse_address(bad, any_port=False, remote_hint="localhost only")
        assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="non-loopback address 10.0.0.1: localhost only"):
        parse_address("10.0.0.1:9000", remote_hint="localhost only")


def test_the_supervisor_takes_fixes_from_the_configured_address(make_rig):
    rig = make_rig(fixes=False, sections={"position": {"udp": "127.0.0.1:0"}})
    sup = rig.sup
    rig.run_for(0.1)
    lst = sup.position_udp
    assert lst is not None
    host, port = lst.address.rsplit(":", 1)
    est = sup.estimator
    used0 = est.fixes_used
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    wall = __import__("time").time()
    for doc in ({"x_m": 0.0, "y_m": 0.0, "age_s": 0.02, "sigma_m": 0.01},
                {"x_m": 0.0, "y_m": 0.0, "t_realtime_s": wall, "seq": 2},
                {"x_m": 0.0, "y_m": 0.0, "age_s": 5.0},                # stale
                {"x_m": 0.0, "y_m": 0.0, "t_realtime_s": wall + 60.0},  # future
                {"x_m": 1e9, "y_m": 0.0, "age_s": 0.0}):               # outside the workspace
        s.sendto(msgpack.packb(doc), (host, int(port)))
    s.sendto(b"\xc1 not msgpack", (host, int(port)))
    s.close()
    wait_until(lambda: lst.counts["received"] == 6, 5.0, what="datagrams received")
    rig.run_for(0.1)
    st = sup.status()["position_udp"]
    assert {k: st[k] for k in ("used", "stale", "future", "malformed", "refused")} == \
        {"used": 2, "stale": 1, "future": 1, "malformed": 1, "refused": 1}
    assert est.fixes_used - used0 == 2
    from slipd.ctl import status_lines

    assert any("position udp" in x and "stale 1" in x for x in status_lines(sup.status()))


def test_the_documented_format_and_sender_work():
    """docs/real-robot.md section 5a: its table names every key and its
    Python sender's datagram is taken (here on loopback); the README names
    the time bases too."""
    import re
    import time
    from pathlib import Path

    from slipd.position_udp import TIME_BASES, FixListener

    root = Path(__file__).resolve().parents[2]
    doc = (root / "docs" / "real-robot.md").read_text()
    sec = doc[doc.index("## 5a. Position fixes"):doc.index("## 6.")]
    readme = (root / "README.md").read_text()
    for key in ("x_m", "y_m", "sigma_m", *TIME_BASES):
        assert f"`{key}`" in sec and key in readme, key
    code = re.search(r"```python\n(.*?)```", sec, re.S).group(1)
    got = []
    lst = FixListener("127.0.0.1", 0, lambda *a: got.append(a), time.monotonic, 0.5, 0.05)
    try:
        port = int(lst.address.rsplit(":", 1)[1])
        exec(code.replace('("192.168.10.2", 7788)', f'("127.0.0.1", {port})'), {})
        wait_until(lambda: lst.counts["received"] == 1, 5.0, what="the documented fix")
    finally:
        lst.close()
    assert lst.counts["used"] == 1 and got[0][:2] == (1.25, -0.40) and got[0][3] == 0.01
