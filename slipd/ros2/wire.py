"""ROS 2's conventions over DDS: names, QoS, and Cyclone DDS's network set-up.

- a ROS topic ``/ns/name`` is the DDS topic ``rt/ns/name``; a service
  ``/ns/node/srv`` is the pair ``rq/ns/node/srvRequest`` (requests) and
  ``rr/ns/node/srvReply`` (replies);
- a relative name resolves in the namespace, ``~/name`` under
  ``/<namespace>/<node>/``, an absolute name stays as it is;
- QoS a ROS 2 peer expects: reliable, volatile, keep last 10 (topics and
  services); ``/tf`` keep last 100; ``/tf_static`` transient local, keep last 1;
  XCDR1 data representation (what rmw_cyclonedds writes).
"""

from __future__ import annotations

import re
from typing import Any

_NAME = re.compile(r"^[A-Za-z_~/][A-Za-z0-9_/]*$")


def resolve(name: str, namespace: str = "/", node: str = "slipd") -> str:
    """The fully qualified ROS name of ``name`` (``cmd_vel`` -> ``/ns/cmd_vel``)."""
    if not _NAME.match(name) or "//" in name or name.endswith("/"):
        raise ValueError(f"{name!r} is not a ROS name (letters, digits, _ and /; "
                         "~/ for the node's own)")
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    if name.startswith("/"):
        return name
    if name.startswith("~"):
        if not name.startswith("~/"):
            raise ValueError(f"{name!r}: a private name starts with ~/")
        return f"{ns}/{node}/{name[2:]}"
    return f"{ns}/{name}"


def topic_name(ros_name: str) -> str:
    """``/ns/name`` -> ``rt/ns/name``."""
    return "rt" + ros_name


def service_names(ros_name: str) -> tuple[str, str]:
    """``/ns/node/srv`` -> (``rq/ns/node/srvRequest``, ``rr/ns/node/srvReply``)."""
    return "rq" + ros_name + "Request", "rr" + ros_name + "Reply"


def qos(depth: int = 10, transient_local: bool = False) -> Any:
    """Reliable, keep last ``depth``, volatile (or transient local), XCDR1."""
    from cyclonedds.qos import Policy, Qos
    from cyclonedds.util import duration

    return Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
               Policy.History.KeepLast(depth),
               Policy.Durability.TransientLocal if transient_local
               else Policy.Durability.Volatile,
               Policy.DataRepresentation(use_cdrv0_representation=True))


def qos_for(ros_name: str) -> Any:
    """The QoS ROS 2 gives ``ros_name`` by default."""
    if ros_name == "/tf":
        return qos(100)
    if ros_name == "/tf_static":
        return qos(1, transient_local=True)
    return qos(10)


LOOPBACK = "lo"


def cyclone_xml(interface: str = LOOPBACK) -> str:
    """Cyclone DDS's configuration: on ``lo`` only, multicast off and the one
    peer 127.0.0.1 (participants found by unicast on loopback); on another
    interface, that interface with Cyclone's defaults (multicast discovery)."""
    if not re.match(r"^[A-Za-z0-9_.:-]{1,15}$", interface):
        raise ValueError(f"{interface!r} is not a network interface name")
    if interface == LOOPBACK:
        return ('<CycloneDDS><Domain id="any"><General><Interfaces>'
                '<NetworkInterface name="lo"/></Interfaces>'
                '<AllowMulticast>false</AllowMulticast></General>'
                '<Discovery><ParticipantIndex>auto</ParticipantIndex>'
                '<MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>'
                '<Peers><Peer address="127.0.0.1"/></Peers></Discovery>'
                '</Domain></CycloneDDS>')
    return ('<CycloneDDS><Domain id="any"><General><Interfaces>'
            f'<NetworkInterface name="{interface}"/></Interfaces></General>'
            '</Domain></CycloneDDS>')


def open_domain(domain_id: int, interface: str = LOOPBACK) -> tuple[Any, Any]:
    """(Domain, DomainParticipant) on ``domain_id`` configured by
    :func:`cyclone_xml`. Keep both referenced; delete the participant before
    the interpreter exits."""
    from cyclonedds.domain import Domain, DomainParticipant

    domain = Domain(domain_id, config=cyclone_xml(interface))
    return domain, DomainParticipant(domain_id)


__all__ = ["LOOPBACK", "cyclone_xml", "open_domain", "qos", "qos_for", "resolve",
           "service_names", "topic_name"]
