"""The gyrocompass's measured error, live: what the error estimator keeps of two headings.

:class:`RunningHeadingError` takes the gyrocompass's and the reference's headings as they
arrive (``heading/gyrocompass``, ``heading/reference`` of the ``motion_sensor``) and keeps
the measured channel ``measured/gyrocompass/heading_error``:

- as the samples come, the difference gyrocompass - reference on the gyrocompass's stamps,
  the reference unwrapped across 0/360 deg and interpolated there by the cubic Hermite curve
  through its two neighbouring samples with three-point (finite-difference) slopes (a
  gyrocompass sample waits for the reference sample after it and one more), not across a
  reference gap longer than ``max_gap_s``, into the running statistics of every channel
  (:class:`~gyro_nodes.core.stats.ChannelStatistics`, batch means with automatic batches:
  no theory gives this channel a correlation time): ``samples``, ``mean``, ``std`` and its
  interval;
- at a summary, the relative latency ``tau`` (positive: the gyrocompass late) with its
  interval, the std left once the reference is shifted by it and the correlation with the
  heading rate, by the offline analysis itself
  (:func:`gyro_nodes.core.heading_error.heading_latency`: a global cubic spline of the
  reference, the regression on the heading rate iterated on the shifted reference) on the
  samples of the last ``latency_window_s`` that the class holds. A single regression gives
  ``sin(w tau) / w`` for a yaw swing of frequency ``w`` (0.94 s for 1.17 s on the shared
  logs); on the same samples the live estimate is the offline one
  (``tests/test_heading_error.py``).

Cost. Per sample: an append and the Hermite step (2-4 us). Per summary (the estimator's
``publish_hz``), when samples came since the last: the fit, linear in the samples held (one
spline, then one evaluation of it and a 2-column least squares per iteration, at most 20),
CPU time measured on the 2-core CI machine under load: 6.7 ms for the shared logs (3125
gyrocompass and 625 reference samples, 12 iterations), 10 ms for an hour at 5 Hz and 1 Hz
(18 000 and 3 600, 4 iterations), 25 ms for an hour of both at 10 Hz (4 iterations): 0.1
to 0.15 ms per iteration and 1000 samples held, so at most about 0.13 s (20 iterations over
an hour of both at 10 Hz) on the executor thread at a publication. No rclpy.
"""

import bisect
import math
from collections import deque
from operator import itemgetter

import numpy as np

from ..core.errors import ParameterError
from ..core.heading_error import heading_latency
from ..core.stats import ChannelStatistics

__all__ = ['MEASURED_GYROCOMPASS', 'HEADING_ERROR_FIELDS', 'RunningHeadingError']

#: The channel's name on ``/diagnostics`` and under ``estimator/``.
MEASURED_GYROCOMPASS = 'measured/gyrocompass/heading_error'
#: What :meth:`RunningHeadingError.summary` gives, in this order on the statistics topic.
HEADING_ERROR_FIELDS = (
    'samples',
    'unaligned',
    'mean',
    'std',
    'std_ci95_low',
    'std_ci95_high',
    'latency_s',
    'corrected_std',
    'corr_rate',
    'latency_ci95_low',
    'latency_ci95_high',
    'latency_samples',
)
_NS = 1_000_000_000
_time = itemgetter(0)  # a reference sample's stamp
_TWO_PI = 2.0 * math.pi


def _wrap(x):
    return (x + math.pi) % _TWO_PI - math.pi


def _nan(v):
    return math.nan if v is None else float(v)


class RunningHeadingError:
    """Running dispersion of gyrocompass - reference heading (module notes).

    Parameters
    ----------
    max_gap_s : float
        The reference is not interpolated across a longer gap.
    window_s : float
        Window of the running statistics.
    lag_s : float
        How much later than the reference a gyrocompass sample may arrive and still be
        aligned: the two headings come on two topics, whose callbacks an executor runs in
        no fixed order, so the reference samples of the last ``lag_s`` are kept (at least
        eight), not a fixed number of them.
    latency_window_s : float
        The latency is estimated on the samples of the last this long (of either heading's
        latest stamp): the cost of a summary is linear in them.
    """

    def __init__(self, max_gap_s=5.0, window_s=600.0, lag_s=30.0, latency_window_s=3600.0):
        self.max_gap_s = float(max_gap_s)
        self.window_s = float(window_s)
        self.max_gap_ns = int(round(float(max_gap_s) * _NS))
        self.hold_ns = int(round(float(latency_window_s) * _NS))
        # the samples of the last latency_window_s, as sent (headings in rad, not
        # unwrapped): stamps (ns) and headings of the gyrocompass and of the reference
        self.held_gyro = (deque(), deque())
        self.held_ref = (deque(), deque())
        self._fit = None  # the last heading_latency result (False: too few); None: redo
        self.lag_ns = int(round(float(lag_s) * _NS))
        self.stats = ChannelStatistics(window_s=window_s)
        self.ref = deque()  # (t_ns, heading rad, unwrapped), the last lag_s of them
        self.pending = deque()  # (t_ns, heading rad) of the gyrocompass, waiting
        self.unaligned = 0
        self.received = 0  # messages of both topics
        self.t0_ns = None
        self._buf_t, self._buf_e = [], []

    def add_reference(self, t_ns, yaw_rad):
        """A reference heading (its Imu's yaw, REP-103)."""
        self.received += 1
        yaw_rad = float(yaw_rad)
        if yaw_rad != yaw_rad:
            return
        h = sent = math.pi / 2.0 - yaw_rad
        if self.ref:
            t_last, h_last = self.ref[-1]
            if t_ns <= t_last:
                return
            h = h_last + _wrap(h - h_last)
        self.ref.append((t_ns, h))
        self._hold(self.held_ref, t_ns, sent)
        while len(self.ref) > 8 and self.ref[0][0] < t_ns - self.lag_ns:
            self.ref.popleft()
        self._align()

    def add_gyro(self, t_ns, yaw_rad):
        """A gyrocompass heading (its Imu's yaw, REP-103)."""
        self.received += 1
        yaw_rad = float(yaw_rad)
        if yaw_rad != yaw_rad:
            self.unaligned += 1
            return
        if self.pending and t_ns <= self.pending[-1][0]:
            self.unaligned += 1
            return
        hg = math.pi / 2.0 - yaw_rad
        self.pending.append((t_ns, hg))
        self._hold(self.held_gyro, t_ns, hg)
        self._align()

    def _hold(self, held, t_ns, h):
        held[0].append(t_ns)
        held[1].append(h)
        self._fit = None
        cut = t_ns - self.hold_ns
        for ts, hs in (self.held_gyro, self.held_ref):
            while ts and ts[0] < cut:
                ts.popleft()
                hs.popleft()

    def _slope(self, i):
        r = self.ref
        lo, hi = max(i - 1, 0), min(i + 1, len(r) - 1)
        if hi - lo < 1 or r[hi][0] - r[lo][0] > 2 * self.max_gap_ns:
            return (r[i + 1][1] - r[i][1]) / (r[i + 1][0] - r[i][0]) if i + 1 < len(r) else 0.0
        return (r[hi][1] - r[lo][1]) / (r[hi][0] - r[lo][0])

    def _align(self):
        r = self.ref
        while self.pending:
            t, hg = self.pending[0]
            if not r:  # no reference yet: wait for it, for lag_s at most
                if t >= self.pending[-1][0] - self.lag_ns:
                    return
                self.pending.popleft()
                self.unaligned += 1
                continue
            if t < r[0][0]:
                self.pending.popleft()
                self.unaligned += 1
                continue
            if len(r) < 3 or t >= r[-2][0]:
                return  # wait for the reference sample after t and one more
            i = bisect.bisect_right(r, t, key=_time) - 1  # r[i][0] <= t < r[i + 1][0]
            self.pending.popleft()
            (t0, h0), (t1, h1) = r[i], r[i + 1]
            dt = t1 - t0
            if dt > self.max_gap_ns:
                self.unaligned += 1
                continue
            m0, m1 = self._slope(i) * dt, self._slope(i + 1) * dt
            s = (t - t0) / dt
            s2, s3 = s * s, s * s * s
            h = (
                (2 * s3 - 3 * s2 + 1) * h0
                + (s3 - 2 * s2 + s) * m0
                + (-2 * s3 + 3 * s2) * h1
                + (s3 - s2) * m1
            )
            dh = (
                (
                    (6 * s2 - 6 * s) * h0
                    + (3 * s2 - 4 * s + 1) * m0
                    + (-6 * s2 + 6 * s) * h1
                    + (3 * s2 - 2 * s) * m1
                )
                / dt
                * _NS
            )
            self._take(t, _wrap(hg - h), dh)

    def _take(self, t_ns, e, rate):
        if self.t0_ns is None:
            self.t0_ns = t_ns
        self._buf_t.append((t_ns - self.t0_ns) / _NS)
        self._buf_e.append(e)

    def held_arrays(self):
        """``(t_gyro_s, heading_gyro, t_ref_s, heading_ref)`` of the samples held, the
        stamps from the earlier first stamp of the two (as ``gyro-errors identify`` takes a
        log's): what :func:`~gyro_nodes.core.heading_error.heading_latency` is given."""
        (gt, gh), (rt, rh) = self.held_gyro, self.held_ref
        tg = np.fromiter(gt, dtype=np.int64, count=len(gt))
        tr = np.fromiter(rt, dtype=np.int64, count=len(rt))
        t0 = int(min(tg[:1].tolist() + tr[:1].tolist()))
        return (
            (tg - t0) * 1e-9,
            np.fromiter(gh, dtype=float, count=len(gh)),
            (tr - t0) * 1e-9,
            np.fromiter(rh, dtype=float, count=len(rh)),
        )

    def latency(self):
        """:func:`~gyro_nodes.core.heading_error.heading_latency` of the samples held
        (None while too few), redone only when a sample came since the last call."""
        if self._fit is None:
            self._fit = False
            if self.held_gyro[0] and self.held_ref[0]:
                try:
                    self._fit = heading_latency(
                        *self.held_arrays(), max_gap_s=self.max_gap_s, window_s=self.window_s
                    )
                except ParameterError:  # fewer than 20 gyrocompass samples inside
                    pass
        return self._fit or None

    def summary(self):
        """``{field: value}`` of :data:`HEADING_ERROR_FIELDS` (nan where undefined)."""
        if self._buf_t:
            self.stats.update(np.asarray(self._buf_t), np.asarray(self._buf_e))
            self._buf_t, self._buf_e = [], []
        st = self.stats.summary()
        ci = st['ci95_variance']
        nan = math.nan
        out = {
            'samples': st['samples'],
            'unaligned': self.unaligned,
            'mean': nan if st['mean'] is None else st['mean'],
            'std': nan if st['std'] is None else st['std'],
            'std_ci95_low': math.sqrt(max(ci[0], 0.0)) if ci else nan,
            'std_ci95_high': math.sqrt(ci[1]) if ci else nan,
            'latency_s': nan,
            'corrected_std': nan,
            'corr_rate': nan,
            'latency_ci95_low': nan,
            'latency_ci95_high': nan,
            'latency_samples': 0,
        }
        fit = self.latency()
        if fit is not None:
            out['latency_s'] = fit['latency_s']
            out['corrected_std'] = _nan(fit['latency_corrected']['std'])
            out['corr_rate'] = _nan(fit['corr_rate'])
            out['latency_ci95_low'] = _nan(fit['latency_ci95_low'])
            out['latency_ci95_high'] = _nan(fit['latency_ci95_high'])
            out['latency_samples'] = fit['samples']
        return out
