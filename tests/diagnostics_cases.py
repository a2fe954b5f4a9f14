"""Seeded random ``/diagnostics`` statuses, and the Python encoder that ``msgs_util/_cdr.c``
replaced, as the reference of the tests and of the benchmark.

:func:`reference_serialize_diagnostic_array` is the code of
``msgs_util.diagnostics.serialize_diagnostic_array`` and ``msgs_util.cdr.cdr_key_values``
before the C encoder, unchanged but for its names. It stays here, and only here: the
production path has one encoder, the C one; the tests show that the two give the same bytes
for every input (``test_diagnostics_encoder.py``), and ``benchmarks/bench_replay.py`` prints
the ratio of their costs on the estimator's own array. Importing this module imports no
rclpy.
"""

import math
import struct

from msgs_util.cdr import ENCAPSULATION, cdr_strings
from msgs_util.diagnostics import Status, value_text

__all__ = [
    'SPECIAL_FLOATS',
    'random_statuses',
    'random_text',
    'reference_serialize_diagnostic_array',
]

#: Floats whose text is a special case of ``f'{v:.9g}'`` or of ``value_text``.
SPECIAL_FLOATS = (
    math.nan,
    -math.nan,
    struct.unpack('<d', struct.pack('<Q', 0x7FF0000000000001))[0],  # signalling NaN
    struct.unpack('<d', struct.pack('<Q', 0xFFFFFFFFFFFFFFFF))[0],  # negative NaN payload
    math.inf,
    -math.inf,
    0.0,
    -0.0,
    5e-324,  # the smallest subnormal
    -2.2250738585072009e-308,  # the largest subnormal, negative
    2.2250738585072014e-308,  # the smallest normal
    1.7976931348623157e308,
    -1e300,
    1e16,
    123456789.0,
    1234567890.0,
    0.1 + 0.2,
    1e-5,
    1e-4,
    0.5,
    -1.5e-7,
)

# Code points of every UTF-8 length: ASCII, Latin-1, Cyrillic, CJK, and beyond the BMP.
_RANGES = ((0x20, 0x7F), (0xA0, 0x100), (0x400, 0x460), (0x4E00, 0x4E40), (0x1F600, 0x1F650))


def random_text(rng, max_len=9, nul=False):
    """A str of 0..``max_len`` code points of every UTF-8 length (no surrogates; NUL only
    with ``nul``: rclpy's strings end at a NUL, so rclpy cannot build one)."""
    out = []
    for _ in range(rng.randrange(max_len + 1)):
        lo, hi = rng.choice(_RANGES)
        out.append(chr(rng.randrange(lo, hi)))
        if nul and rng.random() < 0.05:
            out.append('\x00')
    return ''.join(out)


def _random_float(rng):
    r = rng.random()
    if r < 0.3:
        return rng.choice(SPECIAL_FLOATS)
    if r < 0.6:  # any bit pattern: NaN payloads, subnormals, every exponent
        return struct.unpack('<d', rng.getrandbits(64).to_bytes(8, 'little'))[0]
    return rng.uniform(-1.0, 1.0) * 10.0 ** rng.randrange(-12, 12)


def _random_value(rng, nul):
    kind = rng.randrange(8)
    if kind < 3:
        return _random_float(rng)
    if kind == 3:
        return rng.choice(
            [
                0,
                1,
                -1,
                2**63 - 1,
                -(2**63),
                2**63,
                -(2**63) - 1,
                10**40,
                rng.randrange(-(10**12), 10**12),
            ]
        )
    if kind == 4:
        return rng.choice([True, False, None])
    return random_text(rng, 12, nul)


def random_statuses(rng, max_statuses=4, max_values=8, nul=False):
    """``(statuses, frame_id)``: a seeded random DiagnosticArray's content.

    Names, messages, hardware ids, frame ids, keys and values of random lengths (every
    length mod 4) and random unicode; values floats (:data:`SPECIAL_FLOATS`, random bit
    patterns, ordinary numbers), ints beyond int64, bools, None and text; levels 0 to 3;
    empty statuses and empty value dicts among them. ``rng`` is a ``random.Random``.
    """
    statuses = []
    for _ in range(rng.randrange(max_statuses + 1)):
        values = {}
        for _ in range(rng.randrange(max_values + 1)):
            values[random_text(rng, 10, nul)] = _random_value(rng, nul)
        statuses.append(
            Status(
                random_text(rng, 12, nul),
                rng.randrange(4),
                random_text(rng, 20, nul),
                random_text(rng, 7, nul),
                values,
            )
        )
    return statuses, random_text(rng, 9, nul)


_U32 = struct.Struct('<I')
_PADS = (b'', b'\x00', b'\x00\x00', b'\x00\x00\x00')
_KEY_PADDED = {}  # key str -> its CDR string after each of the 4 alignment pads: (bytes, len)


def _cdr_key_values(parts, offset, pairs):
    append = parts.append
    pack = _U32.pack
    known = _KEY_PADDED
    if len(known) > 4096:
        known.clear()
    for key, text in pairs:
        entry = known.get(key)
        if entry is None:
            raw = key.encode('utf-8')
            cdr = pack(len(raw) + 1) + raw + b'\x00'
            entry = known[key] = tuple((_PADS[p] + cdr, p + len(cdr)) for p in range(4))
        data, n = entry[-offset & 3]
        append(data)
        offset += n
        raw = text.encode('utf-8')
        pad = -offset & 3
        append(_PADS[pad] + pack(len(raw) + 1) + raw + b'\x00')
        offset += pad + 5 + len(raw)
    return offset


def _cdr_values(parts, offset, values):
    return _cdr_key_values(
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


def reference_serialize_diagnostic_array(stamp_ns, statuses, frame_id=''):
    """The CDR bytes of a ``DiagnosticArray``, in Python (the encoder before ``_cdr.c``)."""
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
