"""ROS 2 message types for DDS, generated from the definitions rosbags ships.

Each ROS type ``pkg/msg/Name`` becomes a cyclonedds ``IdlStruct`` named
``pkg::msg::dds_::Name_`` (what rmw_cyclonedds advertises and what a ROS 2
node matches on), with the fields, field order and field types of rosbags'
definition for the distribution asked for (Humble, Jazzy): no message is
written out by hand here, so the bytes on the wire are those of rosbags'
``serialize_cdr`` (tests/ros2/test_types.py holds them to it).

Messages are built and read as rosbags' own message classes (the same
objects its rosbag2 writer takes); :meth:`RosTypes.to_dds` and
:meth:`RosTypes.from_dds` convert between the two.

Services: rosbags ships no ``std_srvs``; ``std_srvs/srv/Trigger`` is
registered from its definition (an empty request, ``bool success``,
``string message``). Over DDS a request or reply carries rmw_cyclonedds'
request header (the client's 64-bit GUID and a 64-bit sequence number)
before the payload: :meth:`RosTypes.service_types` adds both as the first
two members, which puts them right after the encapsulation header.
"""

from __future__ import annotations

import dataclasses
import types as pytypes
from typing import Any

import numpy as np

DISTROS = ("humble", "jazzy")

# ROS 2 base types -> (cyclonedds annotation, NumPy dtype of rosbags' arrays or None).
# byte: an octet on the wire, signed in rosbags' messages (converted both ways).
_BASE: dict[str, tuple[Any, Any]] = {}

# Header members of a service sample (rmw_cyclonedds' cdds_request_header).
REQUEST_HEADER = ("client_guid", "sequence_number")

# std_srvs/srv/Trigger (rosbags has no std_srvs): the request is empty, so
# it carries the one member ROS 2 gives every empty structure.
_TRIGGER = {
    "std_srvs/srv/Trigger_Request": [("structure_needs_at_least_one_member", "uint8")],
    "std_srvs/srv/Trigger_Response": [("success", "bool"), ("message", "string")],
}


def _base_types() -> dict[str, tuple[Any, Any]]:
    if not _BASE:
        import cyclonedds.idl.types as T

        _BASE.update({
            "bool": (bool, None), "byte": (T.uint8, np.int8), "char": (T.uint8, np.uint8),
            "int8": (T.int8, np.int8), "uint8": (T.uint8, np.uint8),
            "int16": (T.int16, np.int16), "uint16": (T.uint16, np.uint16),
            "int32": (T.int32, np.int32), "uint32": (T.uint32, np.uint32),
            "int64": (T.int64, np.int64), "uint64": (T.uint64, np.uint64),
            "float32": (T.float32, np.float32), "float64": (T.float64, np.float64),
            "string": (str, None),
        })
    return _BASE


def dds_type_name(ros_type: str) -> str:
    """``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``."""
    parts = ros_type.split("/")
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"not a ROS 2 type name: {ros_type!r} (want pkg/msg/Name)")
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


def typestore(distro: str) -> Any:
    """rosbags' typestore for ``distro`` with std_srvs/srv/Trigger added."""
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.base import Nodetype

    if distro not in DISTROS:
        raise ValueError(f"ROS 2 distribution {distro!r} unknown; one of {', '.join(DISTROS)}")
    ts = get_typestore(Stores.ROS2_HUMBLE if distro == "humble" else Stores.ROS2_JAZZY)
    ts.register({name: ([], [(f, (Nodetype.BASE, (t, 0))) for f, t in fields])
                 for name, fields in _TRIGGER.items()})
    return ts


class RosTypes:
    """The IDL classes of one ROS 2 distribution, made on first use."""

    def __init__(self, distro: str = "jazzy") -> None:
        self.distro = distro
        self.store = typestore(distro)
        self._idl: dict[str, type] = {}
        self._svc: dict[str, type] = {}

    # -- classes ----------------------------------------------------------------
    def _annotation(self, node: tuple[Any, Any]) -> Any:
        import cyclonedds.idl.types as T
        from rosbags.typesys.base import Nodetype

        kind, desc = node
        if kind == Nodetype.BASE:
            name, bound = desc
            if name == "string" and bound:
                return T.bounded_str[bound]
            if name not in _base_types():
                raise ValueError(f"ROS 2 base type {name!r} has no DDS mapping here")
            return _base_types()[name][0]
        if kind == Nodetype.NAME:
            return self.idl(desc)
        if kind == Nodetype.ARRAY:
            sub, length = desc
            return T.array[self._annotation(sub), length]
        if kind == Nodetype.SEQUENCE:
            sub, bound = desc
            inner = self._annotation(sub)
            return T.sequence[inner, bound] if bound else T.sequence[inner]
        raise ValueError(f"unsupported field node {node!r}")

    def _make(self, ros_type: str, members: list[tuple[str, Any]], dds_name: str) -> type:
        from cyclonedds.idl import IdlStruct

        ann = dict(members)
        short = dds_name.rsplit("::", 1)[-1]
        cls = pytypes.new_class(short, (IdlStruct,), {"typename": dds_name},
                                lambda ns: ns.update({"__annotations__": ann,
                                                      "__module__": __name__}))
        return dataclasses.dataclass(cls)

    def idl(self, ros_type: str) -> type:
        """The IdlStruct class of ``ros_type`` (``pkg/msg/Name``)."""
        cls = self._idl.get(ros_type)
        if cls is None:
            _, fields = self.store.fielddefs[ros_type]
            members = [(name, self._annotation(node)) for name, node in fields]
            cls = self._idl[ros_type] = self._make(ros_type, members, dds_type_name(ros_type))
        return cls

    def service_types(self, srv_type: str) -> tuple[type, type]:
        """(request, reply) classes of ``pkg/srv/Name`` with the request header."""
        import cyclonedds.idl.types as T

        out = []
        for part in ("Request", "Response"):
            ros_type = f"{srv_type}_{part}"
            cls = self._svc.get(ros_type)
            if cls is None:
                _, fields = self.store.fielddefs[ros_type]
                members = [(REQUEST_HEADER[0], T.uint64), (REQUEST_HEADER[1], T.int64)]
                members += [(name, self._annotation(node)) for name, node in fields]
                cls = self._svc[ros_type] = self._make(ros_type, members,
                                                       dds_type_name(ros_type))
            out.append(cls)
        return out[0], out[1]

    # -- values -----------------------------------------------------------------
    def msg(self, ros_type: str, **fields: Any) -> Any:
        """rosbags' message object of ``ros_type``."""
        return self.store.types[ros_type](**fields)

    def to_dds(self, msg: Any, ros_type: str | None = None) -> Any:
        """A rosbags message as an instance of its IdlStruct class."""
        ros_type = ros_type or msg.__msgtype__
        _, fields = self.store.fielddefs[ros_type]
        return self.idl(ros_type)(**{name: self._to(node, getattr(msg, name))
                                     for name, node in fields})

    def _to(self, node: tuple[Any, Any], value: Any) -> Any:
        from rosbags.typesys.base import Nodetype

        kind, desc = node
        if kind == Nodetype.BASE:
            return int(value) & 0xFF if desc[0] == "byte" else value
        if kind == Nodetype.NAME:
            return self.to_dds(value, desc)
        sub = desc[0]
        if isinstance(value, np.ndarray):
            if value.dtype == np.int8:
                value = value.view(np.uint8)
            return value.tolist()
        return [self._to(sub, v) for v in value]

    def from_dds(self, sample: Any, ros_type: str) -> Any:
        """An IdlStruct instance (a DDS sample) as rosbags' message object."""
        _, fields = self.store.fielddefs[ros_type]
        return self.store.types[ros_type](**{name: self._from(node, getattr(sample, name))
                                             for name, node in fields})

    def _from(self, node: tuple[Any, Any], value: Any) -> Any:
        from rosbags.typesys.base import Nodetype

        kind, desc = node
        if kind == Nodetype.BASE:
            return (int(value) ^ 0x80) - 0x80 if desc[0] == "byte" else value
        if kind == Nodetype.NAME:
            return self.from_dds(value, desc)
        sub = desc[0]
        if sub[0] == Nodetype.BASE:
            dtype = _base_types().get(sub[1][0], (None, None))[1]
            if dtype is np.int8:
                return np.asarray(value, dtype=np.uint8).view(np.int8)
            if dtype is not None:
                return np.asarray(value, dtype=dtype)
        return [self._from(sub, v) for v in value]


__all__ = ["DISTROS", "REQUEST_HEADER", "RosTypes", "dds_type_name", "typestore"]
