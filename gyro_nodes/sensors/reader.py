"""Lines of a motion sensor and a gyrocompass -> attitude and heading samples in REP-103.

:class:`MotionReader` takes one line at a time (a bare sentence with its receive time, or a
logger line ``<ISO 8601 stamp> <sentence>``), decodes it (:mod:`.nmea`), counts what it did
with it (:mod:`.counters`: every line has exactly one outcome) and assembles the sentences
of one output cycle into samples:

:class:`AttitudeSample`
    ``(stamp_ns, device_ns, roll, pitch, yaw, rates, quality, yaw_quality, std, source)``
    from a ``PSXN,23``, ``PASHR``, ``PRDID`` or TSS1 line, with the same cycle's rates
    (``PSXN,24``; else a ``ROT``: z only) and device time (``ZDA``, else ``GGA``).
:class:`HeadingSample`
    ``(stamp_ns, device_ns, yaw, heading_deg, rate_z, quality, talker, source,
    gyrocompass)`` from a ``HDT`` or ``THS``; ``gyrocompass`` when its talker is one of
    ``gyrocompass_talkers`` (``HE``, "heading, north seeking gyro", by default); the others
    (``$INHDT`` of the INS) are the reference headings.

Quality (``PSXN,20``, the Seapath's; 0 normal, 1 reduced, 2 invalid): the roll-and-pitch
field governs the attitude, the heading field the heading (the yaw of ``PSXN,23`` and the
INS's own ``HDT``: not a gyrocompass's); the horizontal-position and height fields touch
nothing here. Invalid: the attitude is not produced (an invalid heading leaves the attitude
with ``yaw`` nan); reduced: produced, with its quality, and counted. A ``PASHR``'s IMU
status, a TSS1 status letter and a ``THS`` mode indicator are those sentences' quality.

Cycles: a ``PSXN,24`` (or ``ROT``) that came just before an attitude sentence (nothing in
between, within ``cycle_s``) belongs to it; once one has been seen just *after* an attitude
sentence, the reader holds each attitude until its rates come or the next sentence does
(the first such cycle goes out without its rates). Device time: the first attitude (or
heading) sample after a ``ZDA``/``GGA`` gets that UTC time, later ones that time plus their
receive-time offset from the first, for ``device_max_age_s``; a ``GGA`` (time of day only)
takes the date of the last ``ZDA``, or of the receive stamp (the closest midnight).

Stamps: ``stamp_ns`` is the receive time (a logger line's stamp); a stamp before the
previous line's is refused (``stamp_backwards``), as a ``ZDA``/``GGA`` time before the last
one of its kind (``device_time_backwards``).

No ROS, no files: the node and the offline import feed the same reader.
"""

import datetime
import math
from typing import NamedTuple

from . import conventions as _conv
from .counters import LineCounts, QualityCounts
from .nmea import (
    IGNORED,
    Attitude,
    DeviceTime,
    Heading,
    Quality,
    RateOfTurn,
    Rates,
    Reject,
    decode,
    parse_iso_stamp_ns,
)

__all__ = ['AttitudeSample', 'HeadingSample', 'MotionReader', 'read_logger_lines']

_NS = 1_000_000_000
_DAY_NS = 86_400 * _NS
_DEG = math.pi / 180.0
_EPOCH_DATE = datetime.date(1970, 1, 1)
_DEFAULT_CONVENTION = _conv.Convention()


class AttitudeSample(NamedTuple):
    """One attitude, REP-103.

    Attributes
    ----------
    stamp_ns : int
        Receive (logger) time.
    device_ns : int or None
        The device's UTC time of the cycle, None when none was sent (recently).
    roll, pitch, yaw : float
        rad; ``yaw`` nan when the heading was not sent or is invalid.
    rates : tuple or None
        ``(wx, wy, wz)`` rad/s in the body frame (FLU), a component nan when not measured
        (a ``ROT`` gives only ``wz``); None when no rate came in the cycle.
    quality : int
        0 normal, 1 reduced (invalid ones are not produced).
    yaw_quality : int
        0, 1, or 2 (invalid: ``yaw`` is nan).
    std : tuple or None
        ``(roll, pitch, yaw)`` standard deviations, rad, where the device sends them.
    source : str
        ``'PSXN23'``, ``'PASHR'``, ``'PRDID'`` or ``'TSS1'``.
    """

    stamp_ns: int
    device_ns: object
    roll: float
    pitch: float
    yaw: float
    rates: object
    quality: int
    yaw_quality: int
    std: object
    source: str


class HeadingSample(NamedTuple):
    """One true heading: ``yaw`` rad (REP-103) and ``heading_deg`` as sent.

    ``rate_z`` rad/s from the same talker's ``ROT`` of the cycle (nan without one);
    ``quality`` 0 or 1; ``gyrocompass`` whether the talker is a gyrocompass's.
    """

    stamp_ns: int
    device_ns: object
    yaw: float
    heading_deg: float
    rate_z: float
    quality: int
    talker: str
    source: str
    gyrocompass: bool


_RATES = AttitudeSample._fields.index('rates')
_make_attitude = AttitudeSample._make


def _with_rates(sample, rates):
    """``sample._replace(rates=rates)``, at half its cost."""
    return _make_attitude(sample[:_RATES] + (rates,) + sample[_RATES + 1 :])


class _DeviceClock:
    """UTC of the last ZDA (preferred) or GGA; one anchor per kind of sample."""

    def __init__(self, max_age_ns):
        self.max_age_ns = max_age_ns
        self.last = {'ZDA': None, 'GGA': None}  # kind -> (utc_ns, recv_ns)
        self.anchor = {}  # sample kind -> (utc_ns, recv_ns of its first sample)
        self.zda_date = None

    def utc_of(self, rec, recv_ns):
        """UTC ns of a DeviceTime (GGA: the date resolved)."""
        if rec.date is not None:
            day = (rec.date - _EPOCH_DATE).days
            self.zda_date = rec.date
            return day * _DAY_NS + rec.time_of_day_ns
        # GGA: the day that puts the time closest to the receive time
        base = (recv_ns // _DAY_NS) * _DAY_NS
        best = None
        for d in (-_DAY_NS, 0, _DAY_NS):
            t = base + d + rec.time_of_day_ns
            if best is None or abs(t - recv_ns) < abs(best - recv_ns):
                best = t
        return best

    def set(self, kind, utc_ns, recv_ns):
        self.last[kind] = (utc_ns, recv_ns)
        self.anchor.clear()

    def stamp(self, key, recv_ns):
        last = self.last
        src = last['ZDA']  # preferred to a GGA
        if src is None or not 0 <= recv_ns - src[1] <= self.max_age_ns:
            src = last['GGA']
            if src is None or not 0 <= recv_ns - src[1] <= self.max_age_ns:
                return None
        a = self.anchor.get(key)
        if a is None or a[0] != src[0]:
            self.anchor[key] = (src[0], recv_ns)
            return src[0]
        return a[0] + (recv_ns - a[1])


class MotionReader:
    """Decodes lines, counts them, assembles attitude and heading samples (module notes).

    Parameters
    ----------
    allow_missing_checksum : bool
        Accept NMEA sentences without ``*hh`` (a wrong checksum is always refused).
    gyrocompass_talkers : iterable of str
        Talker ids whose ``HDT``/``THS`` is the gyrocompass's (``HE`` by default).
    cycle_s : float
        Longest gap between an attitude sentence and its rates, and hold of an attitude
        waiting for its rates.
    device_max_age_s : float
        How long a ``ZDA``/``GGA`` time dates later samples.
    conventions : dict, optional
        Overrides of :data:`~gyro_nodes.sensors.conventions.DEFAULT_CONVENTIONS` by kind.

    Attributes
    ----------
    counts : LineCounts
    quality : QualityCounts
    """

    def __init__(
        self,
        *,
        allow_missing_checksum=False,
        gyrocompass_talkers=('HE',),
        cycle_s=0.5,
        device_max_age_s=2.0,
        conventions=None,
    ):
        if not cycle_s > 0:
            raise ValueError(f'cycle_s should be > 0, got {cycle_s}')
        if not device_max_age_s > 0:
            raise ValueError(f'device_max_age_s should be > 0, got {device_max_age_s}')
        self.allow_missing_checksum = bool(allow_missing_checksum)
        self.gyrocompass_talkers = frozenset(gyrocompass_talkers)
        self.cycle_ns = int(round(cycle_s * _NS))
        self.conventions = dict(_conv.DEFAULT_CONVENTIONS)
        self.conventions.update(conventions or {})
        self.counts = LineCounts()
        self.quality = QualityCounts()
        self._clock = _DeviceClock(int(round(device_max_age_s * _NS)))
        self._last_recv = -(2**63)
        self._sxn_quality = None  # the last PSXN,20
        self._pending = None  # an attitude sample held for its rates
        self._pre_rates = None  # (recv_ns, rates) just before an attitude sentence
        self._rot = {}  # talker -> (recv_ns, wz)
        self._last_att_recv = None  # an attitude emitted without rates, then nothing else
        self.expect_rates = False

    # -- lines ----------------------------------------------------------------------
    def feed_logger_line(self, line):
        """Feed ``<ISO 8601 stamp> <sentence>``; returns the samples it completes."""
        stamp, _, sentence = line.partition(' ')
        try:
            recv_ns = parse_iso_stamp_ns(stamp)
        except ValueError:
            self.counts.lines += 1
            self.counts.reject('bad_stamp')
            return ()
        return self.feed(sentence, recv_ns)

    def feed(self, text, recv_ns):
        """Feed one sentence received at ``recv_ns`` (int ns); returns a tuple of samples."""
        c = self.counts
        c.lines += 1
        if recv_ns < self._last_recv:
            c.reject('stamp_backwards')
            return ()
        self._last_recv = recv_ns
        try:
            rec = decode(text, self.allow_missing_checksum)
        except Reject as e:
            c.reject(e.reason)
            return ()
        if rec is IGNORED:
            c.ignored += 1
            return ()
        kind = type(rec)
        if kind is DeviceTime:
            utc = self._clock.utc_of(rec, recv_ns)
            last = self._clock.last[rec.kind]
            if last is not None and utc < last[0]:
                c.reject('device_time_backwards')
                return ()
        c.accepted += 1
        prev = self._pending  # held for its rates: this line is not them, out it goes
        if prev is not None and kind is not Rates:
            self._pending = None
        else:
            prev = None
        if kind is Attitude:
            out = self._attitude(rec, recv_ns)
        elif kind is Rates:
            out = self._rates(rec, recv_ns)
        else:
            self._last_att_recv = None
            out = ()
            if kind is Heading:
                out = self._heading(rec, recv_ns)
            elif kind is Quality:
                self._sxn_quality = rec
            elif kind is RateOfTurn:
                if rec.valid:
                    self._rot[rec.talker] = (recv_ns, -rec.rot_deg_min / 60.0 * _DEG)
            else:  # DeviceTime
                self._clock.set(rec.kind, utc, recv_ns)
        if prev is not None:
            return (prev, *out)
        return out

    def flush(self, now_ns=None):
        """Release an attitude held for its rates (all of it with ``now_ns`` None, else
        once it is older than ``cycle_s``); returns the samples."""
        p = self._pending
        if p is not None and (now_ns is None or now_ns - p.stamp_ns > self.cycle_ns):
            return (self._release(),)
        return ()

    # -- assembly -------------------------------------------------------------------
    def _release(self):
        p, self._pending = self._pending, None
        return p

    def _attitude(self, rec, recv_ns):
        self._last_att_recv = None
        kind, _, roll_deg, pitch_deg, heading, std_deg, quality = rec
        conv = self.conventions.get(kind, _DEFAULT_CONVENTION)
        yaw_quality = 0
        if kind == 'PSXN23':
            q = self._sxn_quality
            if q is not None:
                quality, yaw_quality = q.roll_pitch, q.heading
        quality = quality or 0
        qc = self.quality.counts
        if quality == 2:
            qc['attitude_invalid'] += 1
            self._pre_rates = None
            return ()
        qc['attitude_reduced' if quality == 1 else 'attitude_normal'] += 1
        if heading != heading:
            yaw_quality = 2 if yaw_quality == 2 else 0
        elif yaw_quality == 2:
            heading = math.nan
            qc['attitude_yaw_invalid'] += 1
        elif yaw_quality == 1:
            qc['attitude_yaw_reduced'] += 1
        roll, pitch, yaw = _conv.device_to_rep103(roll_deg, pitch_deg, heading, conv)
        std = None
        if std_deg is not None:
            std = tuple(v * _DEG for v in std_deg)
        rates = None
        pre = self._pre_rates
        self._pre_rates = None
        if pre is not None and recv_ns - pre[0] <= self.cycle_ns:
            rates = pre[1]
        device = self._clock.stamp('attitude', recv_ns)
        if device is None:
            qc['no_device_time'] += 1
        sample = AttitudeSample(
            recv_ns, device, roll, pitch, yaw, rates, quality, yaw_quality, std, kind
        )
        if rates is None:
            rot = self._rot_for(None, recv_ns)
            if rot == rot:
                sample = _with_rates(sample, (math.nan, math.nan, rot))
            if self.expect_rates:
                self._pending = sample
                return ()
            self._last_att_recv = recv_ns
        return (sample,)

    def _rates(self, rec, recv_ns):
        rates = _conv.device_rates_to_rep103(*rec)
        p = self._pending
        if p is not None:
            self._pending = None
            if recv_ns - p.stamp_ns <= self.cycle_ns:
                return (_with_rates(p, rates),)
            self._pre_rates = (recv_ns, rates)
            return (p,)  # too late for it
        if self._last_att_recv is not None and recv_ns - self._last_att_recv <= self.cycle_ns:
            # rates after their attitude: hold the attitudes from now on
            self.expect_rates = True
            self._last_att_recv = None
            return ()
        self._pre_rates = (recv_ns, rates)
        return ()

    def _rot_for(self, talker, recv_ns):
        """The z rate of a recent ROT (of ``talker``, or of any talker for None)."""
        if not self._rot:
            return math.nan
        items = self._rot.items() if talker is None else [(talker, self._rot.get(talker))]
        for _, v in items:
            if v is not None and recv_ns - v[0] <= self.cycle_ns:
                return v[1]
        return math.nan

    def _heading(self, rec, recv_ns):
        kind, talker, heading_deg, quality = rec
        gyro = talker in self.gyrocompass_talkers
        if not gyro and self._sxn_quality is not None:
            quality = max(quality, self._sxn_quality.heading)
        qc = self.quality.counts
        if quality == 2:
            qc['heading_invalid'] += 1
            return ()
        qc['heading_reduced' if quality == 1 else 'heading_normal'] += 1
        device = self._clock.stamp(('heading', talker), recv_ns)
        if device is None:
            qc['no_device_time'] += 1
        return (
            HeadingSample(
                recv_ns,
                device,
                _conv.heading_to_yaw(heading_deg),
                heading_deg,
                self._rot_for(talker, recv_ns),
                quality,
                talker,
                kind,
                gyro,
            ),
        )


def read_logger_lines(lines, reader=None, **kwargs):
    """Samples of logger lines (an iterable of str, e.g. an open file), in order.

    ``reader`` (or a new :class:`MotionReader` of ``kwargs``) keeps the counts.
    """
    reader = reader if reader is not None else MotionReader(**kwargs)
    feed = reader.feed_logger_line
    for line in lines:
        yield from feed(line)
    yield from reader.flush()
