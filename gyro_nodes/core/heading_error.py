"""The installed gyrocompass's measured error: its heading against a reference heading.

Where a gyrocompass (``$HEHDT``) and a reference (the INS's ``$INHDT``) both send the true
heading, their difference is the gyrocompass's error plus the reference's (small for an
INS: 0.01-0.1 deg) plus what their timing makes of the turning ship. :func:`heading_error`
takes the two as arrays and gives:

- the difference ``e = heading_gyro - heading_ref`` on the gyrocompass's stamps, the
  reference unwrapped across 0/360 deg and interpolated there by a cubic spline (not
  across a gap of the reference longer than ``max_gap_s``), wrapped to ``(-pi, pi]``;
- its running dispersion with a 95 % interval: :class:`~gyro_nodes.core.stats.ChannelStatistics`
  over the run with automatic batch means (no theory gives this channel a correlation
  time), as the estimator keeps every channel;
- the relative latency: a gyrocompass late by ``tau`` reads ``h(t - tau) ~ h(t) - tau
  h'(t)``, so ``e = b - tau h'(t) + noise`` with ``h'`` the reference's heading rate (the
  spline's derivative). ``tau`` is the least-squares slope (sign changed) of ``e`` on
  ``h'``, the regression repeated on ``h_gyro(t) - h_ref(t - tau)`` until the step is below
  1 ns (Gauss-Newton on the shift: one regression gives ``sin(w tau)/w`` for a yaw of
  frequency ``w``); its 95 % interval from the spread of the same estimate over
  ``n_batches`` consecutive batches of equal duration (batch means: a Student interval with
  ``n_batches - 1`` degrees of freedom, the batches long against the yaw period);
- the difference corrected for that latency, ``h_gyro(t) - h_ref(t - tau)``, and its std
  (with its interval);
- its spectral peak (Welch on the uniform gyrocompass stamps) and, given the roll, the
  correlation of ``e`` with the roll angle.

Angles in radians, headings clockwise from north (``heading = pi/2 - yaw``: the sign of a
difference of headings is minus that of the yaws). No ROS, no files.
"""

import math

import numpy as np

from .errors import ParameterError
from .stats import ChannelStatistics

__all__ = ['HeadingError', 'heading_error', 'heading_latency']

_MIN_SAMPLES = 20
_ITERATIONS = 20


def _wrap(x):
    return np.angle(np.exp(1j * x))  # to (-pi, pi]


class HeadingError(dict):
    """The result of :func:`heading_error`: a JSON-ready dict (module notes), with
    ``e_t_s`` and ``e`` (arrays, not JSON) as attributes."""

    e_t_s = None
    e = None


def _segments(t, max_gap_s):
    cuts = np.flatnonzero(np.diff(t) > max_gap_s) + 1
    return list(zip(np.r_[0, cuts], np.r_[cuts, t.size], strict=True))


class _Reference:
    """Cubic splines of the unwrapped reference, one per segment between gaps longer than
    ``max_gap_s``; :meth:`at` gives value and derivative, nan outside the segments."""

    def __init__(self, t_ref, h_ref, max_gap_s):
        from scipy.interpolate import CubicSpline  # scipy: loaded when it runs

        self.pieces = [
            (t_ref[a], t_ref[b - 1], CubicSpline(t_ref[a:b], h_ref[a:b]))
            for a, b in _segments(t_ref, max_gap_s)
            if b - a >= 4
        ]

    def at(self, t):
        val = np.full(t.size, np.nan)
        der = np.full(t.size, np.nan)
        for lo, hi, cs in self.pieces:
            inside = (t >= lo) & (t <= hi)
            val[inside] = cs(t[inside])
            der[inside] = cs(t[inside], 1)
        return val, der


def _std_row(st):
    s = st.summary()
    ci = s['ci95_variance']
    return {
        'samples': s['samples'],
        'mean': s['mean'],
        'std': s['std'],
        'std_ci95_low': math.sqrt(max(ci[0], 0.0)) if ci else None,
        'std_ci95_high': math.sqrt(ci[1]) if ci else None,
        'batches': s['batches'],
        'batch_s': s['batch_s'],
    }


class _Aligned:
    """The gyrocompass's samples inside the reference's splines: stamps ``t``, headings
    ``hg``, the reference ``ref`` and its rate ``rate`` there, the difference ``e``."""

    def __init__(self, t, hg, ref, rate, reference):
        self.t, self.hg, self.ref, self.rate, self.reference = t, hg, ref, rate, reference
        self.e = _wrap(hg - ref)


def _prepare(t_gyro_s, heading_gyro, t_ref_s, heading_ref, max_gap_s, n_batches):
    """The arrays checked, the reference sorted, unwrapped and splined, the gyrocompass's
    samples inside it (:class:`_Aligned`)."""
    tg = np.asarray(t_gyro_s, dtype=float).ravel()
    hg = np.asarray(heading_gyro, dtype=float).ravel()
    tr = np.asarray(t_ref_s, dtype=float).ravel()
    hr = np.asarray(heading_ref, dtype=float).ravel()
    if tg.shape != hg.shape or tr.shape != hr.shape:
        raise ParameterError('heading', None, 'each heading needs one stamp per sample')
    n_batches = int(n_batches)
    if n_batches < 3:
        raise ParameterError('n_batches', n_batches, 'must be >= 3')
    ok = np.isfinite(tr) & np.isfinite(hr)
    tr, hr = tr[ok], hr[ok]
    order = np.argsort(tr, kind='stable')
    tr, hr = tr[order], np.unwrap(hr[order])
    ok = np.isfinite(tg) & np.isfinite(hg)
    tg, hg = tg[ok], hg[ok]
    reference = _Reference(tr, hr, float(max_gap_s))
    ref, rate = reference.at(tg)
    keep = np.isfinite(ref)
    if np.count_nonzero(keep) < _MIN_SAMPLES:
        raise ParameterError(
            'heading',
            None,
            f'{np.count_nonzero(keep)} gyrocompass samples within the reference: at least '
            f'{_MIN_SAMPLES} are needed',
        )
    return _Aligned(tg[keep], hg[keep], ref[keep], rate[keep], reference)


def _latency(prep, window_s, n_batches):
    """The latency's part of :func:`heading_error` (``latency_*``, ``latency_corrected``)."""
    t, hg_t, reference = prep.t, prep.hg, prep.reference
    out = {}
    # latency: e = b - tau h' by least squares, iterated on the shifted reference
    # (Gauss-Newton on h_g(t) - h_ref(t - tau)): one regression alone gives sin(w tau)/w
    # for a yaw of frequency w, 4.5 % short at 10.7 s and 0.9 s
    tau = 0.0
    shifted, srate = prep.ref, prep.rate
    iterations = 0
    for _ in range(_ITERATIONS):
        ok = np.isfinite(shifted)
        A = np.column_stack([np.ones(np.count_nonzero(ok)), srate[ok]])
        step = -float(np.linalg.lstsq(A, _wrap(hg_t[ok] - shifted[ok]), rcond=None)[0][1])
        if tau == 0.0:
            out['latency_first_regression_s'] = step
        tau += step
        iterations += 1
        shifted, srate = reference.at(t - tau)
        if abs(step) < 1e-9:
            break
    out['latency_iterations'] = iterations
    ok = np.isfinite(shifted)
    resid = _wrap(hg_t - shifted)
    edges = np.linspace(t[0], t[-1], n_batches + 1)
    slopes = []
    for k in range(n_batches):
        sel = ok & (t >= edges[k]) & ((t < edges[k + 1]) if k < n_batches - 1 else True)
        if np.count_nonzero(sel) >= 3 and np.ptp(srate[sel]) > 0:
            Ak = np.column_stack([np.ones(np.count_nonzero(sel)), srate[sel]])
            slopes.append(tau - float(np.linalg.lstsq(Ak, resid[sel], rcond=None)[0][1]))
    out['latency_s'] = tau
    out['latency_ci95_low'] = out['latency_ci95_high'] = None
    out['latency_batches'] = len(slopes)
    if len(slopes) >= 3:
        from scipy.stats import t as student  # scipy: loaded when it runs

        sl = np.asarray(slopes)
        half = float(student.ppf(0.975, sl.size - 1)) * float(np.std(sl, ddof=1))
        half /= math.sqrt(sl.size)
        out['latency_ci95_low'], out['latency_ci95_high'] = tau - half, tau + half
    st2 = ChannelStatistics(window_s=window_s)
    st2.update(t[ok], resid[ok])
    out['latency_corrected'] = _std_row(st2)
    return out


def heading_latency(
    t_gyro_s, heading_gyro, t_ref_s, heading_ref, *, max_gap_s=5.0, window_s=600.0, n_batches=10
):
    """The relative latency of the two headings and the difference corrected for it: the
    ``latency_*`` and ``latency_corrected`` entries of :func:`heading_error` (with
    ``samples``, ``corr_rate`` and ``latency_iterations``), by the same code on the same
    arrays, without the raw statistics, the spectrum and the roll.

    The live channel (:class:`gyro_nodes.pipeline.heading_error.RunningHeadingError`) calls
    it on the samples it holds. Cost: one cubic spline of the reference and, per iteration
    (at most 20; the step falls below 1 ns in about 8 on the shared logs), one evaluation of
    it at the gyrocompass's stamps: linear in the samples.

    Raises
    ------
    ParameterError
        As :func:`heading_error`.
    """
    prep = _prepare(t_gyro_s, heading_gyro, t_ref_s, heading_ref, max_gap_s, n_batches)
    out = _latency(prep, window_s, n_batches)
    out['samples'] = int(prep.t.size)
    out['corr_rate'] = (
        float(np.corrcoef(prep.e, prep.rate)[0, 1]) if np.std(prep.rate) > 0 else None
    )
    return out


def heading_error(
    t_gyro_s,
    heading_gyro,
    t_ref_s,
    heading_ref,
    *,
    max_gap_s=5.0,
    window_s=600.0,
    n_batches=10,
    roll_t_s=None,
    roll=None,
):
    """The gyrocompass's measured error against a reference heading (module notes).

    Parameters
    ----------
    t_gyro_s, heading_gyro : array_like (n,)
        The gyrocompass's stamps (s, increasing) and headings (rad, clockwise from north,
        any wrap).
    t_ref_s, heading_ref : array_like (m,)
        The reference's, on the same time axis.
    max_gap_s : float
        The reference is not interpolated across a longer gap.
    window_s : float
        Window of the running statistics (:class:`ChannelStatistics`).
    n_batches : int
        Batches of the latency's interval (>= 3).
    roll_t_s, roll : array_like, optional
        The roll angle (rad) on its stamps, for the correlation of the error with it.

    Returns
    -------
    HeadingError
        ``raw`` and ``latency_corrected``: ``samples, mean, std, std_ci95_low/high``
        (rad); ``latency_s`` with ``latency_ci95_low/high`` (positive: the gyrocompass is
        late); ``peak_period_s``; ``corr_roll`` (None without the roll); ``corr_rate``
        (with the heading rate); ``overlap_s``.

    Raises
    ------
    ParameterError
        Fewer than 20 common samples, mismatched shapes, bad settings.
    """
    prep = _prepare(t_gyro_s, heading_gyro, t_ref_s, heading_ref, max_gap_s, n_batches)
    t, e, rate = prep.t, prep.e, prep.rate
    out = HeadingError()
    out['overlap_s'] = float(t[-1] - t[0])
    st = ChannelStatistics(window_s=window_s)
    st.update(t, e)
    out['raw'] = _std_row(st)
    out.update(_latency(prep, window_s, n_batches))
    out['rate_std'] = float(np.std(rate))
    out['corr_rate'] = float(np.corrcoef(e, rate)[0, 1]) if np.std(rate) > 0 else None
    # spectral peak (Welch, on the median step)
    from scipy.signal import welch  # scipy: loaded when it runs

    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1], dt)
    eu = np.interp(grid, t, e - e.mean())
    f, p = welch(eu, fs=1.0 / dt, nperseg=min(grid.size, int(round(256.0 / dt))))
    band = f > 0
    out['peak_period_s'] = float(1.0 / f[band][np.argmax(p[band])]) if band.any() else None
    out['corr_roll'] = None
    if roll is not None:
        rt = np.asarray(roll_t_s, dtype=float).ravel()
        rv = np.asarray(roll, dtype=float).ravel()
        fin = np.isfinite(rt) & np.isfinite(rv)
        rt, rv = rt[fin], rv[fin]
        inside = (t >= rt[0]) & (t <= rt[-1]) if rt.size >= 2 else np.zeros(t.size, bool)
        if np.count_nonzero(inside) >= _MIN_SAMPLES:
            r = np.interp(t[inside], rt, rv)
            out['corr_roll'] = float(np.corrcoef(e[inside], r)[0, 1])
    out.e_t_s, out.e = t, e
    return out
