"""The hand-written framing of the hot sentences against ``pynmea2``'s, line for line.

:func:`gyro_nodes.sensors.nmea.decode` frames the common form of ``$PSXN,20..24`` and of
the talker sentences by hand and leaves everything else to the library;
:func:`~gyro_nodes.sensors.nmea.decode_library` frames every sentence with the library (the
reference). On every line here both give the same outcome: the same record, float for
float to the bit, or the same reject reason. Then the reader on each: the same counts by
reason, the same quality counts and the same samples. Lines: the shared Nathaniel B.
Palmer logs (skipped where absent), generated Seapath and gyrocompass lines in several
number formats, the fuzz test's mutations (tests/test_sensors_nmea.py) and edge cases of
the framing (each one a place where the hand-written rules and the library's pattern could
part).

Cost: about 1 s (some 60 000 lines through both paths).
"""

import functools
import math
import operator
import random
from pathlib import Path

import pytest

from gyro_nodes.sensors import nmea as nmea_mod
from gyro_nodes.sensors import reader as reader_mod
from gyro_nodes.sensors.nmea import Reject, decode, decode_library
from gyro_nodes.sensors.reader import MotionReader
from test_sensors_nmea import _GOOD, _mutations

REPO = Path(__file__).resolve().parents[1]
NBP = REPO / '..' / 'shared' / 'data' / 'nbp1406'
LOGS = [NBP / 'NBP1406_s330-2014-08-01', NBP / 'NBP1406_gyr1-2014-08-01']
T0 = 1_406_851_200_000_000_000


def nmea(body):
    cs = functools.reduce(operator.xor, map(ord, body), 0)
    return f'${body}*{cs:02X}'


def _bits(value):
    """A record as nested tuples with every float as its hex (bit-exact, nan-safe)."""
    if isinstance(value, float):
        return ('f', 'nan' if value != value else value.hex())
    if isinstance(value, tuple):
        return (type(value).__name__, *(_bits(v) for v in value))
    return value


def _outcome(fn, line, allow):
    try:
        return _bits(fn(line, allow))
    except Reject as e:
        return ('reject', e.reason)


def _generated(rng, n):
    """Seapath cycles and gyrocompass headings with the numbers written several ways
    (fixed decimals, integers, signs, exponents, empty fields, lower-case checksums)."""

    def num(v):
        form = rng.randrange(8)
        if form == 0:
            return f'{v:.0f}'
        if form == 1:
            return f'{v:+.3f}'
        if form == 2:
            return f'{v:.2e}'
        if form == 3:
            return repr(v)
        return f'{v:.2f}'

    out = []
    for k in range(n):
        roll, pitch = rng.gauss(0, 5), rng.gauss(0, 2)
        head = rng.uniform(0, 360)
        sec = k // 10
        hms = f'{sec // 3600 % 24:02d}{sec // 60 % 60:02d}{sec % 60:02d}'
        body = [
            f'INZDA,{hms}.{k % 10}0,01,08,2014,,',
            f'PSXN,20,{rng.choice("0000012")},0,{rng.choice("00012")},{rng.choice("00012")}',
            f'PSXN,23,{num(roll)},{num(pitch)},{num(head)},{num(rng.gauss(0, 1))}',
            f'PSXN,24,{num(rng.gauss(0, 1))},{num(rng.gauss(0, 1))},{num(rng.gauss(0, 1))},0.0',
            f'INHDT,{num(head)},T',
            f'HEHDT,{num((head + 0.3) % 360)},T',
            f'HEROT,{num(rng.gauss(0, 30))},{rng.choice("AAV")}',
            f'GPTHS,{num(head)},{rng.choice("AEMSV")}',
            f'INGGA,{sec % 86400:06d}.00,2200.110899,S,01756.359432,W,1,12,0.7,-2.76,M,4.67,M,,',
            'INVTG,215.11,T,239.79,M,9.1,N,16.9,K,A',
            'PSXN,22,0.03,-0.80',
        ]
        for b in body:
            line = nmea(b)
            if rng.random() < 0.1:
                line = line[:-2] + line[-2:].lower()
            out.append(line)
    return out


_EDGES = [
    # the library's pattern takes these; they read the same by hand or are left to it
    nmea('PSXN,23,0.35,-1.74,218.26,0.58')[:-2] + '1b',  # wrong checksum, lower case
    nmea('PSXN,20,0,0,0,0')[:-2] + '3b',
    nmea('PSXN,20,0,0,0,0')[:-1] + 'G',
    nmea('PSXN,20,0,0,0,0')[:-1],
    nmea('PSXN,20,0,0,0,0').replace('*', '**'),
    '$' + nmea('PSXN,20,0,0,0,0'),
    nmea('PSXN,20,0,0,0,0') + ' ',
    nmea('PSXN,20,0,0,0,0') + '\r\n',
    ' ' + nmea('PSXN,20,0,0,0,0'),
    nmea('PSXN,20,0,0,0,0 '),
    nmea('PSXN,20, 0,0,0,0'),
    nmea('PSXN,20,0,0,0,0,0'),
    nmea('PSXN,20,0,0,0'),
    nmea('PSXN,20'),
    nmea('PSXN,'),
    nmea('PSXN'),
    nmea('PSXN,,'),
    nmea('PSXN,21,1'),
    nmea('PSXN,26,0,44.5000,0.7800,-0.9000,NRP'),
    nmea('PSXN,23'),
    nmea('PSXN,23,,,,'),
    nmea('PSXN,23,1,2,,4'),
    nmea('PSXN,23,1_0,2,3,4'),
    nmea('PSXN,23, 1.5 ,2,3,4'),
    nmea('PSXN,23,nan,0,0,0'),
    nmea('PSXN,23,-0.0,0,0,0'),
    nmea('PSXN,23,1e1,-1E1,3.6e2,0'),
    nmea('PSXN,23,90,90,360,0'),
    nmea('PSXN,23,90.0001,0,0,0'),
    nmea('PSXN,23,1,2,3,4*5'),
    nmea('PSXN,24,1000,-1000,1000.5,0'),
    nmea('PSXN,24,inf,0,0,0'),
    nmea('PSXN,24,1,2'),
    nmea('psxn,23,1,2,3,4'),
    nmea('PSXn,23,1,2,3,4'),
    nmea('PSXNN,23,1,2,3,4'),
    nmea('P SXN,23,1,2,3,4'),
    nmea('INHDT,218.26,T'),
    nmea('inHDT,218.26,T'),
    nmea('INhdt,218.26,T'),
    nmea('I1HDT,218.26,T'),
    nmea('1IHDT,218.26,T'),
    nmea('I_HDT,218.26,T'),
    nmea('I HDT,218.26,T'),
    nmea('PIHDT,218.26,T'),
    nmea('INHDT,218.26'),
    nmea('INHDT,'),
    nmea('INHDT'),
    nmea('INHDT,,T'),
    nmea('INHDT,360.0,T,extra'),
    nmea('INHDT,-0.0,T'),
    nmea('INHDTX,218.26,T'),
    nmea('INHD,218.26,T'),
    nmea('INHDQ,HDT'),
    nmea('INHDQ,HDT,1'),
    nmea('GPGGQ,GGA'),
    nmea('INZDA,000000.17,01,08,2014,,'),
    nmea('INZDA,000000.17,31,02,2014,,'),
    nmea('INZDA,000000,01,08,2014,,'),
    nmea('INZDA,000000.,01,08,2014,,'),
    nmea('INZDA,240000.00,01,08,2014,,'),
    nmea('INZDA,0000001,01,08,2014,,'),
    nmea('INZDA,000000.17,01,08'),
    nmea('INZDA,000000.17,1,8,2014'),
    nmea('INZDA,000000.17,01,08,2014,,,,,'),
    nmea('INGGA,235959.90,2200.110899,S,01756.359432,W,1,12,0.7,-2.76,M,4.67,M,,'),
    nmea('INGGA,'),
    nmea('HEROT,-12.5,A'),
    nmea('HEROT,-12.5,X'),
    nmea('HEROT,-60001,A'),
    nmea('HEROT,-12.5'),
    nmea('GPTHS,218.53,A'),
    nmea('GPTHS,218.53,Z'),
    nmea('GPTHS,218.53'),
    nmea('GPQQQ,1,2'),
    nmea('INVTG,215.11,T,239.79,M,9.1,N,16.9,K,A'),
    nmea('INVTG'),
    nmea('INRMC,000000.16,A,2200.110899,S,01756.359432,W,9.1,215.11,010814,24.7,W,A'),
    nmea('PASHR,085335.000,224.19,T,-01.26,+00.83,+00.00,0.101,0.113,0.267,1,0'),
    nmea('PRDID,-1.50,2.30,45.00'),
    nmea('PSXN,23,0.35,\t1,2,3'),
    nmea('PSXN,23,0.35,\r1,2,3'),
    nmea('PSXN,23,0.35,$1,2,3'),
    nmea('INHDT,218.26,T\x00'),
    nmea('INHDT,218.2\x7f,T'),
    '$PSXN,23,1,2,3,4*',
    '$*00',
    '$',
    '$PSXN,20,0,0,0,0*3B*3B',
]


def _lines():
    rng = random.Random(1406)
    lines = list(_GOOD) + _EDGES + _generated(rng, 2000)
    lines += list(_mutations(rng, 12_000))
    for path in LOGS:
        if path.is_file():
            with open(path) as f:
                lines += [line.rstrip('\n').partition(' ')[2] for line in f]
    return lines


@pytest.mark.parametrize('allow', [False, True])
def test_every_line_decodes_as_the_library_decodes_it(allow):
    lines = _lines()
    fast = 0
    for line in lines:
        assert _outcome(decode, line, allow) == _outcome(decode_library, line, allow), line
        s = line.strip()
        if s.isascii() and s[:1] == '$':
            try:
                fast += nmea_mod._frame_common(s) is not None
            except Reject:
                fast += 1
    # the comparison is not vacuous: the hand-written framing took the bulk of the lines
    # (the generated ones and the intact fuzz lines, 11 of every 13 generated)
    assert fast > 20_000, fast


def test_the_generated_hot_lines_all_take_the_fast_framing():
    rng = random.Random(24)
    for line in _generated(rng, 200):
        assert nmea_mod._frame_common(line) is not None, line


def _read(lines, allow, decoder, monkeypatch):
    monkeypatch.setattr(reader_mod, 'decode', decoder)
    r = MotionReader(allow_missing_checksum=allow)
    out = []
    for i, line in enumerate(lines):
        out.extend(r.feed(line, T0 + (i // 3) * 20_000_000))
    out.extend(r.flush())
    return r, [_bits(s) for s in out]


@pytest.mark.parametrize('allow', [False, True])
def test_the_reader_counts_and_samples_as_with_the_library(allow, monkeypatch):
    lines = _lines()
    with monkeypatch.context() as m:
        ref, ref_samples = _read(lines, allow, decode_library, m)
    r, samples = _read(lines, allow, decode, monkeypatch)
    assert r.counts.balanced() and r.counts.lines == len(lines)
    assert r.counts.as_dict() == ref.counts.as_dict()
    assert r.quality.as_dict() == ref.quality.as_dict()
    assert samples == ref_samples
    assert len(samples) > 10_000 and r.counts.rejected > 1000  # both sides exercised
    # the reason counts of every kind, not only their total
    assert all(ref.counts.rejects[k] > 0 for k in ('checksum', 'garbled', 'unknown'))


def test_logger_lines_read_as_with_the_library(monkeypatch):
    """Logger lines (stamps parsed, some bad) through ``feed_logger_line`` on both paths."""
    rng = random.Random(7)
    lines = []
    for i, s in enumerate(_lines()[:30_000]):
        stamp = f'2014-08-01T00:{(i // 600) % 60:02d}:{(i // 10) % 60:02d}.{i % 10}00000Z'
        if i % 97 == 0:  # not a stamp, or one going back
            stamp = rng.choice([stamp[:13] + 'x' + stamp[14:], '2014-08-01T00:00:00.0Z'])
        lines.append(f'{stamp} {s}')
    got = []
    for decoder in (decode_library, decode):
        monkeypatch.setattr(reader_mod, 'decode', decoder)
        r = MotionReader()
        out = [_bits(x) for line in lines for x in r.feed_logger_line(line)]
        out += [_bits(x) for x in r.flush()]
        got.append((r.counts.as_dict(), r.quality.as_dict(), out))
    assert got[0] == got[1]
    c = got[0][0]
    assert c['rejected_bad_stamp'] > 0 and c['rejected_stamp_backwards'] > 0
    assert len(got[0][2]) > 5000


def test_bits_tells_floats_apart():
    """The comparison above would see a sign of zero or a last bit."""
    assert _bits(0.0) != _bits(-0.0)
    assert _bits(1.0) != _bits(math.nextafter(1.0, 2.0))
    assert _bits((1.0, math.nan)) == _bits((1.0, math.nan))
