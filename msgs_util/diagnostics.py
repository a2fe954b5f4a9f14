"""``diagnostic_msgs/DiagnosticArray`` and ``std_msgs/Float64MultiArray`` from plain data.

What a node publishes and what an offline replay writes into a bag are built here from the
same plain records, so that the two are the same messages. A status is a
:class:`Status` (name, level, message, hardware id, ``{key: value}``); values are turned
into the ``KeyValue`` strings by :func:`value_text`. This module knows nothing about the
nodes; it imports the message packages only when a message is built. The serializers build
the bytes directly with the string writer of :mod:`msgs_util.cdr` (the one CDR layer), so
that the nodes and the replay publish and store the wire bytes without rclpy messages.
"""

import math
import struct
from typing import NamedTuple

from .cdr import ENCAPSULATION, cdr_key_values, cdr_strings

__all__ = [
    'LEVELS',
    'Status',
    'diagnostic_array',
    'float64_multi_array',
    'serialize_diagnostic_array',
    'serialize_float64_multi_array',
    'value_text',
]

#: ``DiagnosticStatus`` levels by name (the byte values of the message).
LEVELS = {'OK': 0, 'WARN': 1, 'ERROR': 2, 'STALE': 3}


class Status(NamedTuple):
    """One ``diagnostic_msgs/DiagnosticStatus``."""

    name: str
    level: int
    message: str
    hardware_id: str
    values: dict


def value_text(value):
    """The ``KeyValue.value`` of a value: floats with 9 significant digits, ``nan``."""
    if isinstance(value, float):
        return 'nan' if math.isnan(value) else f'{value:.9g}'
    return str(value)


def diagnostic_array(stamp_ns, statuses):
    """A ``diagnostic_msgs/DiagnosticArray`` stamped ``stamp_ns`` holding ``statuses``.

    Parameters
    ----------
    stamp_ns : int
        Header stamp, nanoseconds.
    statuses : iterable of Status

    Returns
    -------
    diagnostic_msgs.msg.DiagnosticArray
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from .convert import ns_to_stamp

    arr = DiagnosticArray()
    arr.header.stamp = ns_to_stamp(stamp_ns)
    for s in statuses:
        st = DiagnosticStatus()
        st.level = bytes([int(s.level)])
        st.name = s.name
        st.message = s.message
        st.hardware_id = s.hardware_id
        st.values = [KeyValue(key=str(k), value=value_text(v)) for k, v in s.values.items()]
        arr.status.append(st)
    return arr


def float64_multi_array(data, labels):
    """A ``std_msgs/Float64MultiArray`` of ``data``, one dimension labelled by ``labels``.

    ``layout.dim[0].label`` is the comma-separated ``labels``, its ``size`` and ``stride`` the
    number of values.
    """
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    values = [float(x) for x in data]
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=','.join(labels), size=len(values), stride=len(values))
    ]
    msg.data = values
    return msg


# --- serialized directly: the same bytes, without building rclpy messages ------------------


_U32 = struct.Struct('<I')
_PADS = (b'', b'\x00', b'\x00\x00', b'\x00\x00\x00')


def serialize_diagnostic_array(stamp_ns, statuses, frame_id=''):
    """The CDR bytes of :func:`diagnostic_array` ``(stamp_ns, statuses)``, built directly.

    What a publisher that takes serialized messages publishes (``Publisher.publish(bytes)``)
    and what a bag stores; decoded by rclpy and ``rosbags`` as the message itself.
    """
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    parts = [ENCAPSULATION, struct.pack('<iI', sec, nsec)]
    offset = cdr_strings(parts, 8, (frame_id,))
    statuses = list(statuses)
    pad = -offset & 3
    parts.append(_PADS[pad] + _U32.pack(len(statuses)))
    offset += pad + 4
    for s in statuses:
        parts.append(bytes([int(s.level) & 0xFF]))
        offset = cdr_strings(parts, offset + 1, (s.name, s.message, s.hardware_id))
        pad = -offset & 3
        parts.append(_PADS[pad] + _U32.pack(len(s.values)))
        offset += pad + 4
        offset = _cdr_values(parts, offset, s.values)
    return b''.join(parts)


def _cdr_values(parts, offset, values):
    """Append the CDR of the ``KeyValue`` s of ``values`` (``{key: value}``) to ``parts``
    (:func:`msgs_util.cdr.cdr_key_values` of ``(str(key), value_text(value))``; a built-in
    float is formatted inline, ``f'{value:.9g}'``, which is :func:`value_text`'s text for it,
    ``'nan'`` for every NaN included). Returns the offset after the last string."""
    return cdr_key_values(
        parts,
        offset,
        (
            (
                key if type(key) is str else str(key),
                f'{value:.9g}' if type(value) is float else value_text(value),
            )
            for key, value in values.items()
        ),
    )


def serialize_float64_multi_array(data, labels):
    """The CDR bytes of :func:`float64_multi_array` ``(data, labels)``, built directly."""
    values = [float(x) for x in data]
    n = len(values)
    parts = [ENCAPSULATION, _U32.pack(1)]  # layout.dim: one dimension
    offset = cdr_strings(parts, 4, (','.join(labels),))
    pad = -offset & 3
    # size, stride, layout.data_offset, then the count of data
    parts.append(_PADS[pad] + struct.pack('<4I', n, n, 0, n))
    offset += pad + 16
    if n:  # the elements of a non-empty float64[] are aligned to 8 (an empty one: nothing)
        parts.append(b'\x00' * (-offset & 7) + struct.pack(f'<{n}d', *values))
    return b''.join(parts)
