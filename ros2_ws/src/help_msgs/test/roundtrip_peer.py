"""Peer process of the help_msgs round-trip test, and the deterministic message filler both
sides share.

Run as a script it echoes every help_msgs message type it receives on ``/roundtrip/in/<Type>``
back on ``/roundtrip/out/<Type>`` and serves ``/roundtrip/plan_path`` (help_msgs/srv/PlanPath),
answering ``status="optimal"`` only when the request arrived exactly as filled.
"""

from __future__ import annotations

import importlib
import re
import sys

MESSAGE_TYPES = (
    "GridCell",
    "Region",
    "Conflict",
    "HelpRequest",
    "HelpOffer",
    "HelpConfirmation",
    "HelpAck",
    "RobotState",
    "WorldState",
)

_SEQUENCE = re.compile(r"^sequence<(?P<inner>[^,>]+)(?:, ?\d+)?>$")
_ARRAY = re.compile(r"^(?P<inner>.+)\[(?P<size>\d+)\]$")


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/Type`` (``help_msgs/GridCell``) or ``pkg/msg/Type``."""
    parts = type_name.split("/")
    package, name = parts[0], parts[-1]
    return getattr(importlib.import_module(f"{package}.msg"), name)


def _scalar(type_name: str, seed: int):
    if type_name == "boolean":
        return True  # the default is False
    if type_name in ("string", "wstring") or type_name.startswith("string<"):
        return f"value-{seed}-äß"
    if type_name in ("float", "double", "float32", "float64"):
        return seed + 0.5
    if type_name in ("octet", "byte"):
        return bytes([seed % 256])
    if type_name == "char":
        return seed % 128
    if type_name.startswith("uint") or type_name.startswith("int"):
        return seed % 120 + 1
    return None


def fill(message, seed: int = 1):
    """Set every field of ``message`` to a non-default value derived from ``seed``."""
    for index, (field, type_name) in enumerate(message.get_fields_and_field_types().items()):
        value_seed = seed * 31 + index
        sequence = _SEQUENCE.match(type_name)
        if sequence:
            inner = sequence.group("inner")
            setattr(message, field, [_element(inner, value_seed + k) for k in range(2)])
            continue
        scalar = _scalar(type_name, value_seed)
        if scalar is not None:
            setattr(message, field, scalar)
        elif type_name == "builtin_interfaces/Time":
            getattr(message, field).sec = value_seed
            getattr(message, field).nanosec = value_seed * 1000
        else:
            fill(getattr(message, field), value_seed)
    return message


def _element(type_name: str, seed: int):
    scalar = _scalar(type_name, seed)
    if scalar is not None:
        return scalar
    return fill(message_class(type_name)(), seed)


def main() -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from help_msgs.srv import PlanPath

    rclpy.init()
    node = rclpy.create_node("roundtrip_peer")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    keep = []
    for name in MESSAGE_TYPES:
        cls = message_class(f"help_msgs/{name}")
        publisher = node.create_publisher(cls, f"/roundtrip/out/{name}", qos)
        keep.append(node.create_subscription(cls, f"/roundtrip/in/{name}", publisher.publish, qos))

    def serve(request, response):
        expected = fill(PlanPath.Request(), 7)
        response = fill(response, 8)
        response.status = "optimal" if request == expected else "error"
        return response

    keep.append(node.create_service(PlanPath, "/roundtrip/plan_path", serve))
    print("ready", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
