"""Decoding of one attitude or heading sentence: NMEA 0183 on ``pynmea2``, TSS1 by hand.

Library
-------
The NMEA framing, the checksum and the sentence types are ``pynmea2``'s (1.19, MIT). Both
``pynmeagps`` (1.1, BSD, maintained, user-defined payloads) and ``pynmea2`` were installed
and tried on the shared Nathaniel B. Palmer logs (10 000 lines); ``pynmea2`` is the one:

- it knows every sentence needed but one: Seapath's ``PSXN,20/21/22/23/24`` (with the
  field definitions of the Seapath manual), ``PASHR`` (the RT300 attitude form),
  ``PRDID``, ``HDT``, ``ROT``, ``ZDA``, ``GGA``; ``THS`` is added below as a three-line
  subclass, its own extension mechanism. ``pynmeagps`` takes proprietary payloads only as
  one user-defined definition per manufacturer (``SXN``), not per ``PSXN`` subtype, so the
  Seapath sentences would be decoded here by field position anyway;
- its ``parse(line, check=True)`` refuses a sentence without a checksum and ``check=False``
  accepts one, which is exactly the rule wanted (a sentence without a checksum only where
  the user allows it); ``pynmeagps`` cannot parse a sentence that has none;
- its bare parse is 4.9x faster on the same lines (4.3 us a line against 21 us, this
  machine), which is the budget of a 24 h, 10 Hz log (4.3 M lines: 18 s against 90 s).

Against it: its last release is from January 2023 (``pynmeagps`` released monthly in
2025-26), and its attribute access swallows conversion errors (it returns the raw text).
So the fields are read here from the sentence's ``data`` by the indices of the library's
own field tables, and converted with checks (:func:`_num`); the parse is one call. If the
library went away, the one function to replace is :func:`decode_library`.

Speed: the hot sentences framed by hand
---------------------------------------
Issue 18 asks for ``gyro-errors import`` of a 24 h, 10 Hz Seapath log (4.32 M lines) within
1.5x of the library's own bare loop (``pynmea2.parse(sentence, check=True)``, about 3.7 us
a line here). Measured on the benchmark's 1 h log (``benchmarks/bench_nmea.py``,
docs/benchmarks.md), the library's parse *inside* :func:`decode` took most of the budget:
decoding alone was 1.2-1.3x the bare loop (4.5-4.7 us a line: the parse, its regular
expressions, its checksum, its sentence object, then the field checks), and the import
2.6x. No work of the reader can be removed to make room (stamps, checksums, checks,
conversion, cycles and counters are the point of it), so the parse of the few sentences of
a motion sensor's cycle is done here by hand, where a line is in their exact common form:

- :func:`_frame_common` takes a stripped ASCII ``$...*hh`` line of ``$PSXN,<subtype>,...``
  or of a talker sentence ``$TTSSS,...`` (``TT`` upper-case letters or digits, the first
  not ``P``, which would make it proprietary; ``SSS`` one of the library's talker types
  whose class it builds plainly: ``HDT``, ``ZDA``, ``GGA``, ``ROT``, ``THS``, and those of
  no use here, ``RMC``, ``VTG``...) with no other ``*``. On such a line the library's
  pattern gives exactly: the checksum over the text between ``$`` and ``*`` (hex digits
  of either case), the sentence's class from ``SSS`` or from the Seapath subtype, and the
  data list (what follows ``PSXN`` or ``TTSSS,``, split at commas). :func:`_frame_common`
  gives the same three, and the same field decoder (``_psxn23`` and the others) takes the
  list: only the framing is written twice;
- every other line (lower-case, ``*`` inside, no checksum, a query, an unknown type, other
  manufacturers, TSS1...) goes to :func:`decode_library`, which is ``pynmea2``'s parse as
  before; ``pynmea2`` stays the library and the reference;
- the checksum is the library's XOR, over the bytes of the text instead of ``ord`` of its
  characters (0.4 us a line of the benchmark's log).

Measured (10 000 lines of the benchmark's log, best of 60 interleaved runs, load 3-5): a
line through :func:`decode` 1.96 us against 4.35 us through :func:`decode_library` (4.52
before, all of it through the library) and 3.83 us for the bare ``pynmea2.parse``; with
the reader's other savings (:mod:`.reader`, :mod:`gyro_nodes.offline.nmea_log`) the reader
went from 1.67x to 1.05x the bare loop on the 24 h log and the import from 2.60x to 1.20x
(1.37x in a run at a higher load).
``tests/test_nmea_fast_path.py`` checks, on the shared logs, generated lines in several
number formats, the fuzz lines and edge cases of the framing, that both paths give the same
record (bit for bit) or the same reject reason for every line, and the reader the same
counts and samples.

TSS1 is not NMEA: a fixed-width line without a checksum (``:XXAAAA SMHHHHQMRRRR SMPPPP``),
decoded by hand here; its layout is its only check (every column is checked).

Each call returns a record (:class:`Attitude`, :class:`Rates`, :class:`Quality`,
:class:`Heading`, :class:`RateOfTurn`, :class:`DeviceTime`), :data:`IGNORED` for a sound
sentence of no use, or raises :class:`Reject` with the reason (see
:mod:`gyro_nodes.sensors.counters`). Values stay in the device's units and signs here;
:mod:`gyro_nodes.sensors.conventions` turns them into REP-103.
"""

import datetime
import math
import operator
from functools import reduce
from typing import NamedTuple

import pynmea2
from pynmea2.types.proprietary import ash, rdi, sxn

__all__ = [
    'Attitude',
    'Rates',
    'Quality',
    'Heading',
    'RateOfTurn',
    'DeviceTime',
    'IGNORED',
    'Reject',
    'decode',
    'decode_library',
    'decode_tss1',
    'parse_iso_stamp_ns',
    'split_logger_line',
    'MAX_RATE_DEG_S',
]

#: Rates above this (deg/s) are out of range (no ship turns or rolls at 1000 deg/s).
MAX_RATE_DEG_S = 1000.0

if 'THS' not in pynmea2.TalkerSentence.sentence_types:

    class THS(pynmea2.TalkerSentence):
        """True heading and status (NMEA 0183 4.x), missing from pynmea2 1.19."""

        fields = (('Heading', 'heading', float), ('Mode indicator', 'mode'))


class Attitude(NamedTuple):
    """Roll, pitch (and heading) in the device's convention, degrees.

    ``heading_deg`` nan when not sent; ``std_deg`` ``(roll, pitch, heading)`` accuracies
    or None; ``quality`` the sentence's own (0 normal, 1 reduced, 2 invalid) or None.
    """

    kind: str
    talker: str
    roll_deg: float
    pitch_deg: float
    heading_deg: float
    std_deg: tuple
    quality: object


class Rates(NamedTuple):
    """PSXN,24 rates in the device's convention, deg/s."""

    roll_deg_s: float
    pitch_deg_s: float
    yaw_deg_s: float


class Quality(NamedTuple):
    """PSXN,20: 0 normal, 1 reduced, 2 invalid."""

    horizontal: int
    height: int
    heading: int
    roll_pitch: int


class Heading(NamedTuple):
    """HDT / THS true heading (deg, clockwise from north); ``quality`` 0, 1 or 2."""

    kind: str
    talker: str
    heading_deg: float
    quality: int


class RateOfTurn(NamedTuple):
    """ROT, deg/min, negative when the bow turns to port; ``valid`` from its status."""

    talker: str
    rot_deg_min: float
    valid: bool


class DeviceTime(NamedTuple):
    """ZDA (full date) or GGA (time of day only: ``date`` None)."""

    kind: str
    talker: str
    time_of_day_ns: int
    date: object


class _Ignored:
    __slots__ = ()

    def __repr__(self):
        return 'IGNORED'


#: A sound sentence of a kind the reader has no use for.
IGNORED = _Ignored()


class Reject(Exception):
    """A line refused, with its ``reason`` (one of counters.REJECT_REASONS)."""

    def __init__(self, reason):
        super().__init__(reason)
        self.reason = reason


# the library's field tables: index of each field in a sentence's data
_SXN20 = [sxn.SXN20.name_to_idx[k] for k in ('horiz_qual', 'hgt_qual', 'head_qual', 'rp_qual')]
_SXN23 = [sxn.SXN23.name_to_idx[k] for k in ('roll', 'pitch', 'head')]
_SXN24 = [sxn.SXN24.name_to_idx[k] for k in ('roll_rate', 'pitch_rate', 'yaw_rate')]
_ASHRATT = ash.ASHRATT.name_to_idx
_RDID = [rdi.RDID.name_to_idx[k] for k in ('pitch', 'roll', 'heading')]
_TALKER = pynmea2.TalkerSentence.sentence_types
_HDT = _TALKER['HDT'].name_to_idx['heading']
_THS = [_TALKER['THS'].name_to_idx[k] for k in ('heading', 'mode')]
_ROT = [_TALKER['ROT'].name_to_idx[k] for k in ('rate_of_turn', 'status')]
_ZDA = [_TALKER['ZDA'].name_to_idx[k] for k in ('timestamp', 'day', 'month', 'year')]
_GGA = _TALKER['GGA'].name_to_idx['timestamp']
_LAST_HMS = (None, 0)  # the last sound 'hhmmss' of a ZDA or GGA and its ns
_DATES = {}  # ZDA (day, month, year) texts -> date
#: THS mode indicator -> quality: autonomous normal; estimated (dead reckoning) and manual
#: reduced; simulator and not valid invalid.
_THS_QUALITY = {'A': 0, 'E': 1, 'M': 1, 'S': 2, 'V': 2}
_QUALITY_FLAGS = {'0': 0, '1': 1, '2': 2}
_QUALITIES = {}  # PSXN,20's four flag texts -> Quality (filled below its class)


def _field(data, i):
    if i >= len(data) or not data[i]:
        raise Reject('truncated')
    return data[i]


def _num(data, i):
    """The float of field ``i``: missing/empty truncated, not a number garbled, inf/nan
    out of range."""
    if i >= len(data) or not data[i]:
        raise Reject('truncated')
    try:
        v = float(data[i])
    except ValueError:
        raise Reject('garbled') from None
    if v - v != 0.0:  # inf or nan
        raise Reject('out_of_range')
    return v


def _opt_num(data, i):
    if i >= len(data) or not data[i]:
        return math.nan
    return _num(data, i)


def _angles(roll, pitch, heading):
    if not (-90.0 <= roll <= 90.0 and -90.0 <= pitch <= 90.0):
        raise Reject('out_of_range')
    if heading == heading and not 0.0 <= heading <= 360.0:
        raise Reject('out_of_range')


def _rate(v):
    if not -MAX_RATE_DEG_S <= v <= MAX_RATE_DEG_S:
        raise Reject('out_of_range')
    return v


def _time_of_day_ns(text):
    """``hhmmss[.s...]`` -> ns since midnight (checked)."""
    global _LAST_HMS
    head = text[:6]
    last = _LAST_HMS  # one tuple, replaced whole: safe across threads
    if head == last[0]:  # consecutive times share their second (a sound one)
        return last[1] + _fraction_ns(text)
    if len(text) < 6 or not head.isdigit():
        raise Reject('garbled')
    hh, mm, ss = int(text[:2]), int(text[2:4]), int(text[4:6])
    frac_ns = _fraction_ns(text)
    if hh > 23 or mm > 59 or ss > 60:
        raise Reject('out_of_range')
    sec_ns = ((hh * 60 + mm) * 60 + ss) * 1_000_000_000
    _LAST_HMS = (head, sec_ns)
    return sec_ns + frac_ns


def _fraction_ns(text):
    """The ns of ``hhmmss[.s...]``'s fraction (checked)."""
    frac_ns = 0
    if len(text) > 6:
        frac = text[7:]
        if text[6] != '.' or (frac and not frac.isdigit()):
            raise Reject('garbled')
        frac_ns = int((frac + '000000000')[:9]) if frac else 0
    return frac_ns


def decode(text, allow_missing_checksum=False):
    """Decode one sentence (``$...``, or a TSS1 line ``:...``).

    Parameters
    ----------
    text : str
        One sentence, with or without its line end.
    allow_missing_checksum : bool
        Accept a NMEA sentence that has no ``*hh`` (a wrong one is always refused).

    Returns
    -------
    Attitude, Rates, Quality, Heading, RateOfTurn, DeviceTime or IGNORED

    Raises
    ------
    Reject
        With ``reason`` ``checksum``, ``no_checksum``, ``garbled``, ``truncated``,
        ``unknown`` or ``out_of_range``.

    Notes
    -----
    A sentence of the hot kinds in their exact common form is framed and checksummed by
    :func:`_frame_common` (module notes, *Speed*); every other goes to ``pynmea2``. Both
    hand the same field list to the same field decoder.
    """
    s = text.strip()
    if not s or not s.isascii():
        raise Reject('garbled')
    c = s[0]
    if c == '$':
        framed = _frame_common(s)
        if framed is not None:
            handler, data, talker = framed
            return handler(data, talker)
    elif c == ':':
        return decode_tss1(s)
    else:
        raise Reject('garbled')
    return decode_library(s, allow_missing_checksum)


def decode_library(text, allow_missing_checksum=False):
    """:func:`decode` with every NMEA sentence framed by ``pynmea2`` (the reference of the
    fast framing, and the path of every sentence that it does not take)."""
    s = text.strip()
    if not s or not s.isascii():
        raise Reject('garbled')
    if s[0] == ':':
        return decode_tss1(s)
    if s[0] != '$':
        raise Reject('garbled')
    try:
        msg = pynmea2.parse(s, check=not allow_missing_checksum)
    except pynmea2.ChecksumError as e:
        raise Reject('checksum' if '*' in s else 'no_checksum') from e
    except pynmea2.SentenceTypeError as e:
        raise Reject('unknown') from e
    except (ValueError, IndexError, KeyError, TypeError, AttributeError) as e:
        # ParseError is a ValueError; a proprietary sentence too short for the library's
        # subtype dispatch (``$PSXN*hh``) raises IndexError in its constructor
        raise Reject('garbled') from e
    handler = _HANDLERS.get(type(msg))
    if handler is None:
        return IGNORED  # a sentence that pynmea2 knows and that is of no use here
    talker = msg.talker if isinstance(msg, pynmea2.TalkerSentence) else ''
    return handler(msg.data, talker)


_R23, _P23, _H23 = _SXN23
_Q0, _Q1, _Q2, _Q3 = _SXN20
_ZDA_D, _ZDA_M, _ZDA_Y = _ZDA[1:]
_RR24, _PR24, _YR24 = _SXN24


def _psxn23(data, talker):
    try:  # the common case in one go; anything odd is sorted out by the checked path
        roll, pitch, heading = float(data[_R23]), float(data[_P23]), float(data[_H23])
        if -90.0 <= roll <= 90.0 and -90.0 <= pitch <= 90.0 and 0.0 <= heading <= 360.0:
            return Attitude('PSXN23', 'P', roll, pitch, heading, None, None)
    except (ValueError, IndexError):
        pass
    roll, pitch = _num(data, _R23), _num(data, _P23)
    heading = _opt_num(data, _H23)
    _angles(roll, pitch, heading)
    return Attitude('PSXN23', 'P', roll, pitch, heading, None, None)


def _psxn24(data, talker):
    m = MAX_RATE_DEG_S
    try:
        r, p, y = float(data[_RR24]), float(data[_PR24]), float(data[_YR24])
        if -m <= r <= m and -m <= p <= m and -m <= y <= m:
            return Rates(r, p, y)
    except (ValueError, IndexError):
        pass
    return Rates(*(_rate(_num(data, i)) for i in _SXN24))


def _psxn20(data, talker):
    try:  # the common case: one look-up
        q = _QUALITIES.get((data[_Q0], data[_Q1], data[_Q2], data[_Q3]))
    except IndexError:
        q = None
    if q is not None:
        return q
    flags = []
    for i in _SXN20:
        q = _QUALITY_FLAGS.get(_field(data, i))
        if q is None:
            raise Reject('out_of_range')
        flags.append(q)
    return Quality(*flags)


_QUALITIES.update(
    {
        (a, b, c, d): Quality(*(_QUALITY_FLAGS[f] for f in (a, b, c, d)))
        for a in '012'
        for b in '012'
        for c in '012'
        for d in '012'
    }
)


def _prdid(data, talker):
    pitch, roll, heading = (_num(data, i) for i in _RDID)
    _angles(roll, pitch, heading)
    return Attitude('PRDID', 'P', roll, pitch, heading, None, None)


def _unknown(data, talker):
    raise Reject('unknown')  # a manufacturer's subtype, or a manufacturer, unknown


def _hdt(data, talker):
    try:
        h = float(data[_HDT])
    except (ValueError, IndexError):
        h = _num(data, _HDT)  # says why
    if not 0.0 <= h <= 360.0:  # nan and inf too
        raise Reject('out_of_range')
    return Heading('HDT', talker, h, 0)


def _ths(data, talker):
    h = _num(data, _THS[0])
    q = _THS_QUALITY.get(_field(data, _THS[1]))
    if q is None or not 0.0 <= h <= 360.0:
        raise Reject('out_of_range')
    return Heading('THS', talker, h, q)


def _rot(data, talker):
    rot = _num(data, _ROT[0])
    status = data[_ROT[1]] if _ROT[1] < len(data) else ''
    if status not in ('A', 'V', ''):
        raise Reject('garbled')
    _rate(rot / 60.0)
    return RateOfTurn(talker, rot, status == 'A')


def _zda(data, talker):
    tod = _time_of_day_ns(_field(data, _ZDA[0]))
    try:
        date = _DATES.get((data[_ZDA_D], data[_ZDA_M], data[_ZDA_Y]))
    except IndexError:
        date = None  # a date seen before: its three fields were sound
    if date is None:
        key = tuple(_field(data, i) for i in _ZDA[1:])
        try:
            date = datetime.date(int(key[2]), int(key[1]), int(key[0]))
        except ValueError:
            raise Reject('out_of_range') from None
        if len(_DATES) > 1000:
            _DATES.clear()
        _DATES[key] = date
    return DeviceTime('ZDA', talker, tod, date)


def _gga(data, talker):
    return DeviceTime('GGA', talker, _time_of_day_ns(_field(data, _GGA)), None)


def _pashr(data, talker):
    roll = _num(data, _ASHRATT['roll'])
    pitch = _num(data, _ASHRATT['pitch'])
    heading = _num(data, _ASHRATT['true_heading'])
    i = _ASHRATT['is_true_heading']
    if i >= len(data) or data[i] != 'T':
        heading = math.nan  # not a true heading
    _angles(roll, pitch, heading)
    std = tuple(
        _opt_num(data, _ASHRATT[k])
        for k in ('roll_accuracy', 'pitch_accuracy', 'heading_accuracy')
    )
    if any(v < 0.0 for v in std):
        raise Reject('out_of_range')
    i = _ASHRATT['imu_status']
    status = data[i] if i < len(data) else ''
    # 0: IMU out (POS MV) or GPS only (Trimble): no inertial attitude
    quality = 2 if status == '0' else 0
    return Attitude('PASHR', 'P', roll, pitch, heading, std, quality)


_TSS1_STATUS = {c: 0 for c in 'UGHF'} | {c: 1 for c in 'ughf'}


def _signed(sign, digits):
    if sign not in ' +-' or len(digits) != 4 or not digits.isdigit():
        raise Reject('garbled')
    v = int(digits)
    return -v if sign == '-' else v


def decode_tss1(s):
    """Decode a TSS1 line ``:XXAAAA SMHHHHQMRRRR SMPPPP`` (stripped of its line end).

    Columns (0-based): 0 ``:``; 1-2 horizontal, 3-6 vertical acceleration (hex, unused);
    7 space; 8 heave sign, 9-12 heave (cm, + up); 13 status (``U G H F`` settled, lower
    case settling: reduced); 14 roll sign, 15-18 roll (0.01 deg, + port up, TSS angle);
    19 space; 20 pitch sign, 21-24 pitch (0.01 deg, + bow up). No checksum: every column
    is checked instead.
    """
    if len(s) != 25:
        raise Reject('truncated' if len(s) < 25 else 'garbled')
    if s[0] != ':' or s[7] != ' ' or s[19] != ' ':
        raise Reject('garbled')
    try:
        int(s[1:7], 16)
    except ValueError:
        raise Reject('garbled') from None
    if not all(c in '0123456789abcdefABCDEF' for c in s[1:7]):
        raise Reject('garbled')
    _signed(s[8], s[9:13])  # heave, checked, not used
    quality = _TSS1_STATUS.get(s[13])
    if quality is None:
        raise Reject('garbled')
    roll = 0.01 * _signed(s[14], s[15:19])
    pitch = 0.01 * _signed(s[20], s[21:25])
    _angles(roll, pitch, math.nan)
    return Attitude('TSS1', '', roll, pitch, math.nan, None, quality)


#: sentence class of pynmea2 -> decoder (a class not here is known and of no use: IGNORED)
_HANDLERS = {
    sxn.SXN23: _psxn23,
    sxn.SXN24: _psxn24,
    sxn.SXN20: _psxn20,
    ash.ASHRATT: _pashr,
    rdi.RDID: _prdid,
    _TALKER['HDT']: _hdt,
    _TALKER['THS']: _ths,
    _TALKER['ROT']: _rot,
    _TALKER['ZDA']: _zda,
    _TALKER['GGA']: _gga,
    sxn.SXN: _unknown,
    ash.ASH: _unknown,
    rdi.RDI: _unknown,
    pynmea2.ProprietarySentence: _unknown,
}


def _ignored(data, talker):
    return IGNORED


# -- the fast framing (module notes, *Speed*) -----------------------------------------
#: the two checksum digits, either case (the library's pattern is case-insensitive)
_HEX = {a + b: int(a + b, 16) for a in '0123456789ABCDEFabcdef' for b in '0123456789ABCDEFabcdef'}
#: PSXN subtype (the library's ``SXN.__new__`` dispatch on ``data[1]``) -> decoder
_FAST_SXN = {
    name[3:]: _HANDLERS.get(cls, _ignored)
    for name, cls in sxn.SXN.sentence_types.items()
    if name.startswith('SXN')
}
#: talker sentence id -> decoder (IGNORED for the known ones of no use), for the classes
#: that the library builds with the plain ``TalkerSentence`` constructor; an id whose
#: third letter is ``Q`` would read as a query and is left to the library
_FAST_TALKER = {
    name: _HANDLERS.get(cls, _ignored)
    for name, cls in _TALKER.items()
    if len(name) == 3
    and name.isalnum()
    and name.isupper()
    and name[2] != 'Q'
    and cls.__init__ is pynmea2.TalkerSentence.__init__
    and cls.__new__ is object.__new__
}
_TALKER_ID = frozenset('ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789')
_XOR = operator.xor


def _frame_common(s):
    """``(decoder, data, talker)`` of a stripped, ASCII ``$...*hh`` sentence in the exact
    form that the library reads as its class (see the module notes), its checksum right;
    None for anything else (the library decides). Raises :class:`Reject` ``checksum``
    for a wrong one.

    The library's pattern on such a line: the ``$``, a sentence type (``PSXN`` proprietary,
    or a talker ``TTSSS,`` of word characters), data without ``*``, ``*`` and two hex
    digits; the checksum is the XOR of everything between ``$`` and ``*``; a proprietary
    sentence's data is what follows ``PSXN`` split at commas (``['', '23', ...]``), a
    talker sentence's what follows ``TTSSS,``.
    """
    if s[-3:-2] != '*':
        return None
    cs = _HEX.get(s[-2:])
    if cs is None:
        return None
    body = s[1:-3]
    if '*' in body:
        return None
    if body[:5] == 'PSXN,':
        data = body[4:].split(',')
        handler = _FAST_SXN.get(data[1])
        talker = ''
    elif body[5:6] == ',' and body[0] != 'P':
        handler = _FAST_TALKER.get(body[2:5])
        talker = body[:2]
        if talker[0] not in _TALKER_ID or talker[1] not in _TALKER_ID:
            return None
        data = body[6:].split(',')
    else:
        return None
    if handler is None:
        return None
    # byte by byte (the bytes of an ASCII str are its characters): 8 bytes at a time
    # through a memoryview of 64-bit words was slower on these 14-30 character sentences
    if reduce(_XOR, body.encode(), 0) != cs:
        raise Reject('checksum')
    return handler, data, talker


_EPOCH = datetime.datetime(1970, 1, 1, tzinfo=datetime.timezone.utc)
_EPOCH_DATE = datetime.date(1970, 1, 1)
_US = datetime.timedelta(microseconds=1)
_LAST = ('', 0)  # the last 'YYYY-MM-DDTHH:MM:SS' read and its ns
_LAST_STAMP = (None, 0)  # the last whole stamp of that form and its ns
_FRAC_SCALE = [10 ** (9 - k) for k in range(10)]


def _seconds(head):
    """ns of 'YYYY-MM-DDTHH:MM:SS' (UTC), or None if it is not that form."""
    if head[10:11] != 'T' or head[13:14] != ':' or head[16:17] != ':':
        return None
    hms = head[11:13] + head[14:16] + head[17:19]
    if not (hms.isascii() and hms.isdigit()):
        return None
    hh, mm, ss = int(hms[:2]), int(hms[2:4]), int(hms[4:])
    if hh > 23 or mm > 59 or ss > 60:
        return None
    try:
        day = (datetime.date.fromisoformat(head[:10]) - _EPOCH_DATE).days
    except ValueError:
        return None
    return (day * 86400 + hh * 3600 + mm * 60 + ss) * 1_000_000_000


def parse_iso_stamp_ns(text):
    """Integer UTC nanoseconds of an ISO 8601 stamp (``2014-08-01T00:00:00.285000Z``).

    A stamp without a zone is UTC; more than 6 fractional digits are kept to the ns.

    Raises
    ------
    ValueError
        If it is not an ISO 8601 date and time.
    """
    global _LAST, _LAST_STAMP
    last = _LAST_STAMP  # one tuple, replaced whole: safe across threads
    if text == last[0]:
        return last[1]  # a cycle's sentences often share their stamp
    # the loggers' form, YYYY-MM-DDTHH:MM:SS.f...Z, without datetime arithmetic, the
    # seconds cached (consecutive lines share them): a third of a line's cost otherwise
    if text[-1:] == 'Z' and text[19:20] == '.':
        frac = text[20:-1]
        if frac.isascii() and frac.isdigit() and len(frac) <= 9:
            head = text[:19]
            last = _LAST
            if head == last[0]:
                ns = last[1] + int(frac) * _FRAC_SCALE[len(frac)]
                _LAST_STAMP = (text, ns)
                return ns
            sec = _seconds(head)
            if sec is not None:
                _LAST = (head, sec)
                ns = sec + int(frac) * _FRAC_SCALE[len(frac)]
                _LAST_STAMP = (text, ns)
                return ns
    extra_ns = 0
    dot = text.find('.')
    if dot > 0:
        end = dot + 1
        while end < len(text) and text[end].isdigit():
            end += 1
        frac = text[dot + 1 : end]
        if len(frac) > 6:
            extra_ns = int((frac[6:] + '000')[:3])
            text = text[: dot + 7] + text[end:]
    dt = datetime.datetime.fromisoformat(text)
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=datetime.timezone.utc)
    return (dt - _EPOCH) // _US * 1000 + extra_ns


def split_logger_line(line):
    """``(stamp_ns, sentence)`` of a logger line ``<ISO 8601 stamp> <sentence>``.

    Raises
    ------
    ValueError
        If the line has no stamp that :func:`parse_iso_stamp_ns` reads.
    """
    stamp, sep, sentence = line.partition(' ')
    if not sep:
        raise ValueError(f'no receive stamp in {line[:40]!r}')
    return parse_iso_stamp_ns(stamp), sentence
