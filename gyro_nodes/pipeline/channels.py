"""The error estimator's channels, without rclpy: their theory (:func:`channel_theory`),
the ``limits`` (:func:`parse_limits`) and health parameters (:func:`check_health`), the
level and message of a channel summary (:func:`channel_level`) and its
``DiagnosticStatus`` fields (:func:`summary_status`); the order of the published
statistics (:data:`STAT_FIELDS`).
"""

import json
import math

from ..core.errors import InfiniteVarianceError, ParameterError
from ..core.simulate import SAMPLING_TOLERANCE, sampling_check
from ..core.stats import batch_parameters
from ..core.theory import harmonic_response, stationary_stats
from .identified import PREDICTED_FIELDS

__all__ = ['STAT_FIELDS', 'REJECT_KEYS', 'BATCH_FACTOR_MIN', 'HEALTH_DEFAULTS', 'is_given',
           'parse_limits', 'channel_theory', 'float_or_nan', 'check_health', 'channel_level',
           'summary_status', 'sampling_note', 'add_sampling']

_NAN = float('nan')

#: Rejection counters of :class:`EstimatorInput`, summed in ``rejected``.
REJECT_KEYS = ('nonfinite', 'out_of_order', 'duplicate', 'gap', 'malformed')
#: Order of ``data`` in the ``estimator/<instrument>/<channel>`` Float64MultiArray.
STAT_FIELDS = ('samples', 'rejected', 'mean', 'std', 'variance', 'ci95_variance_low',
               'ci95_variance_high', 'window_std', 'theory_mean', 'theory_std',
               'theory_variance', 'std_ratio', 'level', 'batch_lag1', 'batch_auto',
               'window_rejected_share', 'good_age_s') + PREDICTED_FIELDS
#: Smallest ``batch_factor`` (batches this many correlation times long) whose 95 % variance
#: interval covers within 1 % of nominal (benchmarks/ci_gauss_markov.py, docs/science.md).
BATCH_FACTOR_MIN = 5.0
#: Defaults of the health parameters of :class:`EstimatorInput` (and the node).
HEALTH_DEFAULTS = {'stale_s': 5.0, 'warn_rejected_share': 0.01, 'error_rejected_share': 0.1}


def is_given(value):
    """A double parameter is given unless it is nan."""
    return not (isinstance(value, float) and math.isnan(value))


def parse_limits(entries):
    """``[(pattern, {'warn_std': x, 'error_std': y}), ...]`` from the ``limits`` strings.

    Entries are ``'<pattern>: warn_std=X, error_std=Y'`` (an fnmatch pattern on the status
    name ``<instrument>/<channel>``; either key optional; the first match applies).

    Raises
    ------
    ParameterError
        For an entry that does not parse, an unknown key or a value that is not > 0.
    """
    out = []
    for entry in entries:
        pattern, sep, rest = str(entry).partition(':')
        pattern = pattern.strip()
        if not sep or not pattern:
            raise ParameterError('limits', entry, "expected '<pattern>: warn_std=X, "
                                 "error_std=Y'")
        rule = {}
        for item in rest.replace(',', ' ').split():
            key, eq, value = item.partition('=')
            if not eq or key not in ('warn_std', 'error_std'):
                raise ParameterError('limits', entry, f'{item!r}: expected warn_std=X or '
                                     'error_std=Y')
            try:
                v = float(value)
            except ValueError:
                raise ParameterError('limits', entry, f'{key} = {value!r} is not a '
                                     'number') from None
            if not (math.isfinite(v) and v > 0):
                raise ParameterError('limits', entry, f'{key} must be a number > 0')
            rule[key] = v
        if not rule:
            raise ParameterError('limits', entry, 'give warn_std and/or error_std')
        if 'warn_std' in rule and 'error_std' in rule and rule['warn_std'] > rule['error_std']:
            raise ParameterError('limits', entry, 'warn_std must not exceed error_std')
        out.append((pattern, rule))
    return out


def _slowest_time(instrument):
    poles = instrument.system.poles()
    re = -poles.real[poles.real < 0]
    return 1.0 / re.min() if re.size else _NAN


_SAMPLING_CACHE = {}
_SAMPLING_CACHE_SIZE = 256


def _sampling(roll, instrument, dt_s, theory_std, rate_derived=False):
    """:func:`~gyro_nodes.core.simulate.sampling_check`, kept for the last few rolls,
    instruments and steps (a theory update of the same ones, e.g. after a gap or in each
    replay of one bag, does not solve the discrete Lyapunov equations again); {} where the
    check cannot be made."""
    key = (json.dumps(roll.as_dict(), sort_keys=True, default=repr), instrument.name,
           json.dumps(instrument.as_dict(), sort_keys=True, default=repr), float(dt_s),
           bool(rate_derived))
    hit = _SAMPLING_CACHE.get(key)
    if hit is None:
        try:
            hit = sampling_check(roll, instrument, dt_s, theory_std,
                                 reconstruction='derived' if rate_derived else None)
        except (ParameterError, InfiniteVarianceError, ArithmeticError, ValueError):
            hit = {}
        if len(_SAMPLING_CACHE) >= _SAMPLING_CACHE_SIZE:
            _SAMPLING_CACHE.pop(next(iter(_SAMPLING_CACHE)))
        _SAMPLING_CACHE[key] = hit
    return hit


def sampling_note(check, dt_s, rate_derived=False):
    """The words of a channel the sampling does not resolve (``check``: one channel's
    :func:`~gyro_nodes.core.simulate.sampling_check`), '' for a resolved one."""
    if check is None or check['resolved']:
        return ''
    derived = ' (the rate derived from the angles)' if rate_derived else ''
    need = check['needed_hz']
    tol = f'{100 * SAMPLING_TOLERANCE:g} %'
    where = (f'sample at {need:.4g} Hz or faster for {tol}' if need
             else f'not within {tol} even at {64 / dt_s:.4g} Hz')
    return (f'sampled at {1.0 / dt_s:.4g} Hz{derived} the output has std '
            f'{check["sampled_std"]:.4g}, '
            f'{100 * (check["ratio"] - 1.0):+.3g} % from the theory: the sampling does not '
            f'resolve this channel ({where})')


def channel_theory(roll, instrument, factor=20.0, dt_s=None, rate_derived=False):
    """Theory of every channel of ``instrument`` under ``roll`` for the error estimator.

    With the roll's sample step ``dt_s``, each channel of an irregular roll also gets
    ``sampled_std``, the exact std of the output that the instrument gives when driven by
    the roll's samples (:func:`~gyro_nodes.core.simulate.sampling_check`: what the
    statistics estimate), and ``sampling_note``, which says so where it differs from ``std``
    by more than :data:`~gyro_nodes.core.simulate.SAMPLING_TOLERANCE` ('' elsewhere); with
    ``rate_derived``, of an instrument that derives the rate from the angles (an input
    without its rate, :mod:`gyro_nodes.pipeline.instrument`).

    Returns
    -------
    dict
        channel -> ``{'mean', 'variance', 'std', 'batch_s', 'tau_bias_s', 'reason'}`` (None
        where undefined, ``reason`` says why), with ``sampled_std`` and ``sampling_note``
        given ``dt_s``. Irregular roll: :func:`stationary_stats` and
        :func:`gyro_nodes.core.stats.batch_parameters` (``factor`` times the longest
        correlation time of the channel's Gaussian part, and its ``tau_bias_s`` for the
        bias correction of the interval); where the compass's product forcing makes
        most of a channel's variance, its fluctuation is as slow as the compass itself, so
        the batches are at least ``factor`` times the instrument's slowest time constant.
        Regular roll: the time averages of the steady state (the ``amplitude`` at the roll
        frequency and the ``amplitude_2w`` of the product forcing), batches ``factor``
        periods.

    Raises
    ------
    ParameterError
        If the instrument is not defined under this roll (an angle-driven instrument under
        rate-form roll).
    """
    out = {}
    if roll.is_random:
        st = stationary_stats(roll, instrument)
        for ch in instrument.channels:
            s = st[ch]
            th = {'mean': s.get('mean'), 'variance': s.get('variance'), 'std': s.get('std'),
                  'batch_s': None, 'tau_bias_s': None, 'reason': s.get('reason')}
            if th['variance'] is not None:
                try:
                    th.update(batch_parameters(roll, instrument, ch, factor))
                except (InfiniteVarianceError, ParameterError, ArithmeticError):
                    pass
                vp = s.get('variance_product')
                if vp is not None and vp > 0.01 * th['variance']:
                    slow = factor * _slowest_time(instrument)
                    if math.isfinite(slow):
                        th['batch_s'] = max(th['batch_s'] or 0.0, slow)
            out[ch] = th
        if dt_s is not None and math.isfinite(dt_s) and dt_s > 0:
            add_sampling(out, roll, instrument, dt_s, rate_derived)
        return out
    hr = harmonic_response(roll, instrument)
    period = 2.0 * math.pi / roll.omega
    for ch in instrument.channels:
        h = hr[ch]
        var = 0.5 * h['amplitude'] ** 2 + 0.5 * h.get('amplitude_2w', 0.0) ** 2
        out[ch] = {'mean': h['mean'], 'variance': var, 'std': math.sqrt(var),
                   'batch_s': factor * period, 'tau_bias_s': None, 'reason': None}
    return out


def add_sampling(theory, roll, instrument, dt_s, rate_derived=False):
    """Set ``sampled_std`` and ``sampling_note`` of every channel of ``theory`` (the
    irregular roll's :func:`channel_theory`) for sampling at ``dt_s``."""
    checks = _sampling(roll, instrument, dt_s, {ch: t['std'] for ch, t in theory.items()},
                       rate_derived)
    for ch, th in theory.items():
        c = checks.get(ch)
        th['sampled_std'] = None if c is None else c['sampled_std']
        th['sampling_note'] = sampling_note(c, dt_s, rate_derived)


def float_or_nan(x):
    """``x`` as a float, nan for None (a summary's values are all floats)."""
    return _NAN if x is None else float(x)


def check_health(values):
    """Validate the health parameters (``stale_s``, ``warn_rejected_share``,
    ``error_rejected_share``) and ``batch_factor`` of the estimator; returns them as floats.

    Raises
    ------
    ParameterError
        ``stale_s`` not finite and > 0, a share outside ``(0, 1]`` or a warn share above the
        error share, ``batch_factor`` below :data:`BATCH_FACTOR_MIN` or not finite.
    """
    out = {}
    for key in HEALTH_DEFAULTS:
        v = float(values.get(key, HEALTH_DEFAULTS[key]))
        out[key] = v
        if key == 'stale_s':
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(key, v, 'must be a finite number > 0')
        elif not 0 < v <= 1:
            raise ParameterError(key, v, 'must be a share in (0, 1]')
    if out['warn_rejected_share'] > out['error_rejected_share']:
        raise ParameterError('warn_rejected_share', out['warn_rejected_share'],
                             f'must not exceed error_rejected_share = '
                             f'{out["error_rejected_share"]}')
    if 'batch_factor' in values:
        f = float(values['batch_factor'])
        if not (math.isfinite(f) and f >= BATCH_FACTOR_MIN):
            raise ParameterError('batch_factor', f, f'must be a finite number >= '
                                 f'{BATCH_FACTOR_MIN} (shorter batches make the 95 % '
                                 'interval cover less than 94 %)')
        out['batch_factor'] = f
    return out


def channel_level(d, th, theory_error):
    """(level byte value, message) of a channel summary.

    STALE (3) before the first sample and when the channel has had no good sample for
    ``stale_s``; ERROR (2) / WARN (1) when the window std exceeds ``error_std`` /
    ``warn_std`` or the share of rejected samples in the window exceeds
    ``error_rejected_share`` / ``warn_rejected_share``; WARN when the interval's batches
    fail the lag-1 check (the interval is too narrow), when it comes from automatic batches
    (no theory: the batch length is not known to exceed the correlation time; on a
    Gauss-Markov process 10 correlation times long such intervals cover 68 % instead of
    95 %, ``benchmarks/ci_gauss_markov.py``), or a ``roll/params`` record was refused; else
    OK. The message gives every reason.
    """
    if d['samples'] == 0:
        level, text = 3, 'no samples yet'
        std = _NAN
    else:
        std = d['window_std'] if d['window_samples'] >= 2 else d['std']
        if math.isnan(std):
            level, text = 3, 'one sample so far'
        else:
            level, text = 0, f'std {std:.4g}'
            if not math.isnan(d['theory_std']):
                text += f' (theory {d["theory_std"]:.4g})'
            elif theory_error:
                text += f' (no theory: {theory_error})'
            elif th.get('reason'):
                text += f' (theory: {th["reason"]})'
    notes = []

    def flag(lv, note):
        nonlocal level
        level = max(level, lv)
        notes.append(note)

    age = d.get('good_age_s', _NAN)
    if d['samples'] and not math.isnan(age) and age > d['stale_s']:
        flag(3, f'no good sample for {age:.4g} s (stale_s {d["stale_s"]:g})')
    share = d.get('window_rejected_share', _NAN)
    if not math.isnan(share):
        if share > d['error_rejected_share']:
            flag(2, f'{100 * share:.3g} % of the window rejected > error_rejected_share '
                 f'{100 * d["error_rejected_share"]:g} %')
        elif share > d['warn_rejected_share']:
            flag(1, f'{100 * share:.3g} % of the window rejected > warn_rejected_share '
                 f'{100 * d["warn_rejected_share"]:g} %')
    if not math.isnan(std):
        if not math.isnan(d['error_std']) and std > d['error_std']:
            flag(2, f'std > error_std {d["error_std"]:.4g}')
        elif not math.isnan(d['warn_std']) and std > d['warn_std']:
            flag(1, f'std > warn_std {d["warn_std"]:.4g}')
    if d.get('ci95_check') == 'lag1':
        flag(1, f'interval too narrow: batches correlated (lag-1 {d["batch_lag1"]:.2f} > '
             f'{d["batch_lag1_limit"]:.2f})')
    elif d.get('ci95_check') == 'auto':
        flag(1, 'interval from automatic batches (no correlation time from the theory): '
             'may be too narrow')
    if d.get('roll_error'):
        flag(1, f'roll/params refused: {d["roll_error"]}')
    if th.get('sampling_note') and d['samples']:
        flag(1, th['sampling_note'])
    if notes:
        text += ('; ' if d['samples'] else ': ') + '; '.join(notes)
    return level, text


def summary_status(name, d):
    """``(name, level, message, hardware_id, values)`` of a channel summary dict: the fields
    of its ``DiagnosticStatus`` (:class:`msgs_util.diagnostics.Status`)."""
    values = dict(d)                      # every key but these two, in order
    values.pop('level', None)
    values.pop('message', None)
    return name, d['level'], d['message'], d['instrument'], values
