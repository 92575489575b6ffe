"""The bridge's DDS encoding against rosbags' CDR codec, for Humble and
Jazzy, and the DDS type names a ROS 2 node matches on."""

from __future__ import annotations

import random

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")

from rosbags.typesys.base import Nodetype  # noqa: E402

from slipd.ros2 import wire  # noqa: E402
from slipd.ros2.types import DISTROS, RosTypes, dds_type_name  # noqa: E402

# Every message the bridge publishes or subscribes.
BRIDGE_MESSAGES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped",
                   "geometry_msgs/msg/PoseWithCovarianceStamped", "nav_msgs/msg/Odometry",
                   "tf2_msgs/msg/TFMessage", "sensor_msgs/msg/JointState",
                   "diagnostic_msgs/msg/DiagnosticArray")

_INT_RANGES = {"int8": (-128, 127), "uint8": (0, 255), "byte": (-128, 127), "char": (0, 255),
               "int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
               "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
               "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1)}
_DTYPES = {"float32": np.float32, "float64": np.float64, **{k: getattr(np, k) for k in (
    "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64")},
    "byte": np.int8, "char": np.uint8}


def _value(ts, node, rng: random.Random):
    kind, desc = node
    if kind == Nodetype.BASE:
        name = desc[0]
        if name == "bool":
            return rng.random() < 0.5
        if name == "string":
            return "".join(rng.choice("abc_/XYZ019 ") for _ in range(rng.randint(0, 12)))
        if name in _INT_RANGES:
            lo, hi = _INT_RANGES[name]
            return rng.randint(lo, hi)
        v = rng.uniform(-1e3, 1e3)
        return float(np.float32(v)) if name == "float32" else v
    if kind == Nodetype.NAME:
        return random_message(ts, desc, rng)
    sub, n = desc
    count = n if kind == Nodetype.ARRAY else rng.randint(0, 3)
    items = [_value(ts, sub, rng) for _ in range(count)]
    if sub[0] == Nodetype.BASE and sub[1][0] in _DTYPES:
        return np.array(items, dtype=_DTYPES[sub[1][0]])
    return items


def random_message(ts, ros_type: str, rng: random.Random):
    _, fields = ts.fielddefs[ros_type]
    return ts.types[ros_type](**{name: _value(ts, node, rng) for name, node in fields})


def nested_types(ts, ros_type: str, out: set[str] | None = None) -> set[str]:
    out = set() if out is None else out
    out.add(ros_type)
    for _, (kind, desc) in ts.fielddefs[ros_type][1]:
        node = desc[0] if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) else (kind, desc)
        if node[0] == Nodetype.NAME and node[1] not in out:
            nested_types(ts, node[1], out)
    return out


@pytest.fixture(scope="module", params=DISTROS)
def types(request) -> RosTypes:
    return RosTypes(request.param)


def _all_types(types: RosTypes) -> list[str]:
    out: set[str] = set()
    for t in BRIDGE_MESSAGES:
        nested_types(types.store, t, out)
    return sorted(out)


def test_every_message_round_trips_against_rosbags(types):
    """For every message the bridge uses and every type nested in it, 20
    random values: the bridge's bytes are rosbags' serialize_cdr's, and
    rosbags' bytes read back by the bridge serialize to the same bytes."""
    ts = types.store
    rng = random.Random(24)
    checked = 0
    for ros_type in _all_types(types):
        for _ in range(20):
            msg = random_message(ts, ros_type, rng)
            ref = bytes(ts.serialize_cdr(msg, ros_type))
            assert ref[:4] == b"\x00\x01\x00\x00"  # CDR little-endian, XCDR1
            ours = types.to_dds(msg, ros_type).serialize()
            assert ours == ref, ros_type
            back = types.from_dds(types.idl(ros_type).deserialize(ref), ros_type)
            assert bytes(ts.serialize_cdr(back, ros_type)) == ref, ros_type
            checked += 1
    assert checked >= 20 * len(BRIDGE_MESSAGES)


def test_trigger_service_framing(types):
    """std_srvs/srv/Trigger over DDS: after the encapsulation header, the
    client's 64-bit GUID and a 64-bit sequence number, then the payload."""
    req_t, rep_t = types.service_types("std_srvs/srv/Trigger")
    b = req_t(client_guid=0x0102030405060708, sequence_number=42,
              structure_needs_at_least_one_member=0).serialize()
    assert b == (b"\x00\x01\x00\x00" + (0x0102030405060708).to_bytes(8, "little")
                 + (42).to_bytes(8, "little") + b"\x00")
    ts = types.store
    rep = rep_t(client_guid=7, sequence_number=3, success=True, message="estop: state estop")
    raw = rep.serialize()
    payload = ts.deserialize_cdr(b"\x00\x01\x00\x00" + raw[20:], "std_srvs/srv/Trigger_Response")
    assert payload.success is True and payload.message == "estop: state estop"


def test_advertised_type_names(types):
    """ROS 2 nodes on rmw_cyclonedds match on the type's name (Python peers
    match on structure, so this is checked here explicitly)."""
    expect = {
        "geometry_msgs/msg/Twist": "geometry_msgs::msg::dds_::Twist_",
        "geometry_msgs/msg/TwistStamped": "geometry_msgs::msg::dds_::TwistStamped_",
        "geometry_msgs/msg/PoseWithCovarianceStamped":
            "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_",
        "nav_msgs/msg/Odometry": "nav_msgs::msg::dds_::Odometry_",
        "tf2_msgs/msg/TFMessage": "tf2_msgs::msg::dds_::TFMessage_",
        "sensor_msgs/msg/JointState": "sensor_msgs::msg::dds_::JointState_",
        "diagnostic_msgs/msg/DiagnosticArray": "diagnostic_msgs::msg::dds_::DiagnosticArray_",
        "std_msgs/msg/Header": "std_msgs::msg::dds_::Header_",
        "builtin_interfaces/msg/Time": "builtin_interfaces::msg::dds_::Time_",
    }
    for ros_type, name in expect.items():
        assert types.idl(ros_type).__idl__.idl_transformed_typename == name
    req_t, rep_t = types.service_types("std_srvs/srv/Trigger")
    assert req_t.__idl__.idl_transformed_typename == "std_srvs::srv::dds_::Trigger_Request_"
    assert rep_t.__idl__.idl_transformed_typename == "std_srvs::srv::dds_::Trigger_Response_"
    with pytest.raises(ValueError, match="pkg/msg/Name"):
        dds_type_name("Twist")


def test_the_test_peer_agrees_with_rosbags(types):
    """The independent peer (tests/ros2/ros_peer.py) writes what rosbags reads."""
    import ros_peer

    ts = types.store
    rng = random.Random(7)
    for ros_type, cls in ros_peer.MESSAGES.items():
        assert cls.__idl__.idl_transformed_typename == dds_type_name(ros_type)
        msg = random_message(ts, ros_type, rng)
        ref = bytes(ts.serialize_cdr(msg, ros_type))
        assert cls.deserialize(ref).serialize() == ref, ros_type


def test_ros_names_and_qos():
    assert wire.resolve("cmd_vel") == "/cmd_vel"
    assert wire.resolve("cmd_vel", "/robot1") == "/robot1/cmd_vel"
    assert wire.resolve("/diagnostics", "/robot1") == "/diagnostics"
    assert wire.resolve("~/estop", "/robot1", "slipd") == "/robot1/slipd/estop"
    assert wire.resolve("~/estop") == "/slipd/estop"
    assert wire.topic_name("/robot1/cmd_vel") == "rt/robot1/cmd_vel"
    assert wire.service_names("/slipd/estop") == ("rq/slipd/estopRequest",
                                                  "rr/slipd/estopReply")
    for bad in ("cmd vel", "a//b", "~estop", "x/"):
        with pytest.raises(ValueError):
            wire.resolve(bad)
    from cyclonedds.qos import Policy

    q = wire.qos_for("/tf")
    assert q[Policy.History] == Policy.History.KeepLast(100)
    assert q[Policy.Reliability].__class__ is Policy.Reliability.Reliable
    assert wire.qos_for("/odom")[Policy.History] == Policy.History.KeepLast(10)
    assert wire.qos_for("/odom")[Policy.Durability] == Policy.Durability.Volatile
    assert wire.qos_for("/tf_static")[Policy.Durability] == Policy.Durability.TransientLocal


def test_cyclone_xml_is_loopback_only():
    x = wire.cyclone_xml()
    assert '<NetworkInterface name="lo"/>' in x
    assert "<AllowMulticast>false</AllowMulticast>" in x
    assert '<Peer address="127.0.0.1"/>' in x
    assert '<NetworkInterface name="eth0"/>' in wire.cyclone_xml("eth0")
    with pytest.raises(ValueError):
        wire.cyclone_xml('lo"/><x')
