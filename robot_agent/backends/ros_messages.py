"""ROS 2 message helpers without rosidl_runtime_py (not available as a wheel): look a message
class up by its type name, and turn any message into a CBOR-able map."""

from __future__ import annotations

import array
import importlib
import re
from typing import Any

_TYPE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)/(?:msg/)?([A-Z][A-Za-z0-9_]*)$")
MAX_SEQUENCE = 256  # long arrays (images, point clouds) are summarised, not copied


def message_class(type_name: str):
    """``sensor_msgs/msg/Range`` (or ``sensor_msgs/Range``) -> the Python message class."""
    m = _TYPE.match(type_name or "")
    if not m:
        raise ValueError(f"not a message type name: {type_name!r} (like sensor_msgs/msg/Range)")
    try:
        module = importlib.import_module(f"{m.group(1)}.msg")
        return getattr(module, m.group(2))
    except (ImportError, AttributeError):
        raise ValueError(f"message type {type_name!r} is not installed") from None


def to_map(msg: Any, depth: int = 0) -> Any:
    if depth > 12:
        return "..."
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: to_map(getattr(msg, name), depth + 1) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (bytes, bytearray)):
        return {"length": len(msg)} if len(msg) > MAX_SEQUENCE else bytes(msg)
    if isinstance(msg, (array.array, list, tuple)) or type(msg).__name__ == "ndarray":
        seq = list(msg)
        if len(seq) > MAX_SEQUENCE:
            return {"length": len(seq), "head": [to_map(v, depth + 1) for v in seq[:16]]}
        return [to_map(v, depth + 1) for v in seq]
    if isinstance(msg, float) and msg != msg:
        return None  # NaN is not finite; CBOR consumers downstream reject it
    if isinstance(msg, (int, float, str, bool)) or msg is None:
        return msg
    return str(msg)


def stamp_seconds(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9
