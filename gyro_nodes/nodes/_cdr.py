"""Hand-written CDR of the three message types on the nodes' hot paths.

rclpy builds a Python object for every message it deserializes (about 36 us for an
``sensor_msgs/Imu``, more than the instrument's own computation) and serializes through
the object too. The nodes therefore subscribe to ``roll/imu`` and the instrument outputs
with ``raw=True`` and publish bytes, encoded and decoded here with :mod:`struct` from the
fixed layout of plain little-endian CDR (XCDR1, encapsulation ``00 01 00 00``): alignment
of every primitive to its size, counted from the end of the 4-byte encapsulation header;
a string is ``uint32`` length (with its NUL), bytes, NUL; a sequence is ``uint32`` count
then its elements. The tests check every function against ``rclpy.serialization`` byte for
byte. (The vectorized decoder of many Imu payloads for bags is
:func:`msgs_util.convert.decode_imu_batch`.)
"""

import struct

__all__ = ['ImuCodec', 'JointStateCodec', 'decode_imu', 'decode_joint_state']

_ENCAP = b'\x00\x01\x00\x00'
_STAMP = struct.Struct('<iIi')  # sec, nanosec, frame id length (with NUL)
_U32 = struct.Struct('<I')
_NS = 1_000_000_000
# Imu doubles after the header: orientation (4), its covariance (9), angular velocity (3),
# its covariance (9), linear acceleration (3), its covariance (9).
_IMU_DOUBLES = struct.Struct('<37d')
IMU_ORIENTATION = slice(0, 4)
IMU_ORIENTATION_COV0 = 4
IMU_ANGULAR_VELOCITY_X = 13
IMU_LINEAR_ACCELERATION_COV0 = 28


def _pad(offset, align):
    return b'\x00' * ((-offset) % align)


def _string(s, offset):
    """CDR of one string at ``offset`` (aligned there); returns (bytes, new offset)."""
    raw = s.encode('utf-8') + b'\x00'
    pad = _pad(offset, 4)
    out = pad + _U32.pack(len(raw)) + raw
    return out, offset + len(out)


def _header(frame_id):
    """(bytes after the stamp up to the end of frame_id, offset reached)."""
    raw = frame_id.encode('utf-8') + b'\x00'
    return raw, 12 + len(raw)


class ImuCodec:
    """Encoder of ``sensor_msgs/Imu`` for one frame id."""

    def __init__(self, frame_id):
        raw, off = _header(frame_id)
        self._len = len(raw)
        self._body = raw + _pad(off, 8)

    def encode(self, t_ns, values):
        """CDR bytes of an Imu stamped ``t_ns`` with the 37 doubles ``values``."""
        sec, nsec = divmod(t_ns, _NS)
        return _ENCAP + _STAMP.pack(sec, nsec, self._len) + self._body + _IMU_DOUBLES.pack(*values)

    @staticmethod
    def roll(angle, rate):
        """The 37 doubles of a roll sample (REP-145 flags: see roll_generator)."""
        v = [0.0] * 37
        if angle is None:
            v[IMU_ORIENTATION_COV0] = -1.0
            v[3] = 1.0
        else:
            import math

            v[0] = math.sin(0.5 * angle)
            v[3] = math.cos(0.5 * angle)
        v[IMU_ANGULAR_VELOCITY_X] = rate
        v[IMU_LINEAR_ACCELERATION_COV0] = -1.0
        return v


def decode_imu(buf):
    """``(t_ns, frame_id bytes, doubles)`` of a CDR ``sensor_msgs/Imu``.

    Raises
    ------
    ValueError
        If the payload is not little-endian CDR or too short.
    """
    if buf[:2] != b'\x00\x01':
        raise ValueError(f'not little-endian CDR (encapsulation {bytes(buf[:2]).hex()})')
    sec, nsec, n = _STAMP.unpack_from(buf, 4)
    end = 16 + n
    frame = bytes(buf[16 : end - 1])
    off = 4 + ((12 + n + 7) & ~7)
    return sec * _NS + nsec, frame, _IMU_DOUBLES.unpack_from(buf, off)


class JointStateCodec:
    """Encoder of ``sensor_msgs/JointState`` with fixed names, positions only.

    The layout after the frame id depends on its length (alignment), so the part after
    the stamp is prepared once per frame id and cached.
    """

    def __init__(self, names):
        self.names = [str(n) for n in names]
        self._n = len(self.names)
        self._doubles = struct.Struct(f'<{self._n}d')
        self._cache = {}

    def _layout(self, frame):
        raw = frame + b'\x00'
        off = 12 + len(raw)
        parts = [raw]
        pad = _pad(off, 4)
        parts.append(pad + _U32.pack(self._n))
        off += len(pad) + 4
        for name in self.names:
            s, off = _string(name, off)
            parts.append(s)
        # a double sequence: count, then alignment to 8 even when it is empty (Fast CDR)
        pad = _pad(off, 4)
        parts.append(pad + _U32.pack(self._n))
        off += len(pad) + 4
        pad = _pad(off, 8)
        parts.append(pad)
        off += len(pad)
        head = b''.join(parts)
        off += 8 * self._n
        tail = b''
        for _ in ('velocity', 'effort'):  # empty
            piece = _pad(off, 4) + _U32.pack(0)
            off += len(piece)
            piece += _pad(off, 8)
            off = off + len(_pad(off, 8))
            tail += piece
        layout = (len(raw), head, tail)
        self._cache[frame] = layout
        return layout

    def encode(self, t_ns, frame, positions):
        """CDR bytes; ``frame`` is the frame id as bytes (UTF-8)."""
        layout = self._cache.get(frame) or self._layout(frame)
        sec, nsec = divmod(t_ns, _NS)
        return (
            _ENCAP
            + _STAMP.pack(sec, nsec, layout[0])
            + layout[1]
            + self._doubles.pack(*positions)
            + layout[2]
        )


def _read_string(buf, off):
    off += (-(off - 4)) % 4
    (n,) = _U32.unpack_from(buf, off)
    return buf[off + 4 : off + 3 + n], off + 4 + n


def decode_joint_state(buf):
    """``(t_ns, names tuple of bytes, positions tuple)`` of a CDR ``sensor_msgs/JointState``.

    Raises
    ------
    ValueError
        If the payload is not little-endian CDR; struct.error if it is truncated.
    """
    if buf[:2] != b'\x00\x01':
        raise ValueError(f'not little-endian CDR (encapsulation {bytes(buf[:2]).hex()})')
    sec, nsec, n = _STAMP.unpack_from(buf, 4)
    off = 16 + n
    off += (-(off - 4)) % 4
    (count,) = _U32.unpack_from(buf, off)
    off += 4
    names = []
    for _ in range(count):
        s, off = _read_string(buf, off)
        names.append(bytes(s))
    off += (-(off - 4)) % 4
    (npos,) = _U32.unpack_from(buf, off)
    off += 4
    off += (-(off - 4)) % 8
    pos = struct.unpack_from(f'<{npos}d', buf, off)
    return sec * _NS + nsec, tuple(names), pos
