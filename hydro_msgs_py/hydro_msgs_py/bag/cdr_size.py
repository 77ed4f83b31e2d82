"""CDR bytes of an in-process rclpy message, cut to their serialized length.

rclpy's serialize_message returns rmw's estimated buffer size, so a message with an empty
float64 array may carry up to 8 uninitialised trailing bytes, which rosbags refuses ("CDR
message size mismatch"). :func:`serialize` cuts them off; DDS delivers the exact length.
"""

from __future__ import annotations

from typing import Any, Final

from rclpy.serialization import serialize_message
from rosidl_parser.definition import (
    AbstractNestedType,
    AbstractSequence,
    AbstractString,
    BasicType,
    NamespacedType,
)

from hydro_msgs_py.bag.layout import BagError

_CDR_SIZES: Final = {
    "boolean": 1, "octet": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
    "int32": 4, "uint32": 4, "float": 4, "int64": 8, "uint64": 8, "double": 8,
}  # fmt: skip
"""Size and alignment [bytes] of each rosidl basic type in CDR (alignment at most 8)."""


def _aligned(offset: int, size: int) -> int:
    return offset + (-offset % size)


def _field_end(field_type: Any, value: Any, offset: int) -> int:
    """Offset just past ``value`` serialized at ``offset`` (CDR, origin after the 4-byte header)."""
    if isinstance(field_type, BasicType):
        size = _CDR_SIZES[field_type.typename]
        return _aligned(offset, size) + size
    if isinstance(field_type, AbstractString):
        return _aligned(offset, 4) + 4 + len(value.encode()) + 1
    if isinstance(field_type, NamespacedType):
        return _message_end(value, offset)
    if isinstance(field_type, AbstractNestedType):
        if isinstance(field_type, AbstractSequence):
            offset = _aligned(offset, 4) + 4
        element = field_type.value_type
        if isinstance(element, BasicType):
            size = _CDR_SIZES[element.typename]
            return _aligned(offset, size) + size * len(value) if len(value) else offset
        for item in value:
            offset = _field_end(element, item, offset)
        return offset
    raise BagError(f"cannot size a field of type {field_type} (wide strings are not supported)")


def _message_end(msg: Any, offset: int) -> int:
    for name, field_type in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES, strict=True):
        offset = _field_end(field_type, getattr(msg, name), offset)
    return offset


def serialize(msg: Any) -> bytes:
    """CDR bytes of an rclpy message, as a subscription receives them.

    rclpy.serialization.serialize_message, cut to the serialized length (4 bytes of
    encapsulation header and the CDR body), so that every bag reader accepts it.

    Args:
        msg: An rclpy message instance.

    Returns:
        The encapsulation header and the CDR body, without rmw's trailing padding.

    Raises:
        BagError: a field type that cannot be sized (wide strings).
    """
    return bytes(serialize_message(msg)[: 4 + _message_end(msg, 0)])

