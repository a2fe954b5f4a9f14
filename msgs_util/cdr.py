"""Serialize a message to CDR exactly as long as its data.

``rclpy.serialization.serialize_message`` returns a buffer as long as rmw_fastrtps's
*estimate* of the serialized size, which counts an 8-byte alignment for every empty sequence
of 8-byte elements (an empty ``JointState.velocity``, an empty ``Float64MultiArray.data``):
the data is right, but up to several bytes of uninitialized memory follow it. ROS decoders
ignore them; others refuse them (``rosbags``: "CDR message size mismatch"), and a bag should
not store process memory. Messages received from DDS do not have the tail: the middleware
sends the actual length.

:func:`serialize_message` computes the exact XCDR1 length of such messages from their type (the
plain CDR of ROS 2: primitives aligned to their size, at most 8, relative to the end of the
4-byte encapsulation header) and cuts the buffer to it, rounded up to 4 bytes as DDS
payloads are. For types with no such sequence it adds nothing to the cost of serializing.
"""

import functools

from rosidl_parser.definition import (
    AbstractNestedType,
    AbstractSequence,
    AbstractString,
    AbstractWString,
    Array,
    BasicType,
    NamespacedType,
)

__all__ = ['serialize_message', 'serialized_size']

_SIZES = {
    'boolean': 1,
    'octet': 1,
    'char': 1,
    'int8': 1,
    'uint8': 1,
    'wchar': 2,
    'int16': 2,
    'uint16': 2,
    'int32': 4,
    'uint32': 4,
    'float': 4,
    'int64': 8,
    'uint64': 8,
    'double': 8,
}


class _Unsupported(ValueError):
    """A type this sizer does not model (wide strings, long double): leave the buffer."""


def _class_of(namespaced):
    import importlib

    module = importlib.import_module('.'.join(namespaced.namespaces))
    return getattr(module, namespaced.name)


@functools.lru_cache(maxsize=256)
def _plan(cls):
    """Return [(field name, slot type)] of a message class."""
    return tuple(zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES))


@functools.lru_cache(maxsize=256)
def _may_overestimate(cls):
    """Whether a message of ``cls`` can hold an empty sequence of 8-byte elements."""
    for _, slot in _plan(cls):
        value_type = slot.value_type if isinstance(slot, AbstractNestedType) else slot
        if isinstance(slot, AbstractSequence) and isinstance(value_type, BasicType):
            if _SIZES.get(value_type.typename, 8) == 8:
                return True
        if isinstance(value_type, NamespacedType) and _may_overestimate(_class_of(value_type)):
            return True
    return False


def _align(offset, alignment):
    return offset + (-offset % alignment)


def _basic_size(basic):
    try:
        return _SIZES[basic.typename]
    except KeyError:
        raise _Unsupported(basic.typename) from None


def _size(value, slot, offset):
    if isinstance(slot, BasicType):
        size = _basic_size(slot)
        return _align(offset, size) + size
    if isinstance(slot, AbstractWString):
        raise _Unsupported('wstring')
    if isinstance(slot, AbstractString):
        return _align(offset, 4) + 4 + len(value.encode('utf-8')) + 1
    if isinstance(slot, NamespacedType):
        for name, field_slot in _plan(type(value)):
            offset = _size(getattr(value, name), field_slot, offset)
        return offset
    if isinstance(slot, AbstractNestedType):
        if isinstance(slot, AbstractSequence):
            offset = _align(offset, 4) + 4
        elif not isinstance(slot, Array):
            raise _Unsupported(type(slot).__name__)
        count = len(value)
        element = slot.value_type
        if isinstance(element, BasicType):
            size = _basic_size(element)
            return _align(offset, size) + size * count if count else offset
        for item in value:
            offset = _size(item, element, offset)
        return offset
    raise _Unsupported(type(slot).__name__)


def serialized_size(msg):
    """Return the exact XCDR1 length of ``msg``, encapsulation header included.

    Raises
    ------
    ValueError
        For wide strings and ``long double``, which this sizer does not model.
    """
    offset = 0
    for name, slot in _plan(type(msg)):
        offset = _size(getattr(msg, name), slot, offset)
    return 4 + offset


def serialize_message(msg):
    """Serialize ``msg`` with rclpy, without the size estimate's uninitialized tail.

    Parameters
    ----------
    msg : rclpy message

    Returns
    -------
    bytes
        What ``rclpy.serialization.serialize_message`` returns, cut to the exact length
        (rounded up to 4 bytes) when the type can make rmw's estimate too long.
    """
    from rclpy.serialization import serialize_message as rclpy_serialize_message

    data = rclpy_serialize_message(msg)
    if _may_overestimate(type(msg)):
        try:
            exact = _align(serialized_size(msg), 4)
        except _Unsupported:
            return data
        if exact < len(data):
            data = data[:exact]
    return data
