"""What the error estimator node does, without rclpy.

- :class:`EstimatorInput`: one instrument output through its gate, the start-up settling,
  a :class:`~gyro_nodes.core.stats.ChannelStatistics` per channel with batches from the
  theory (:func:`~gyro_nodes.pipeline.channels.channel_theory`), and the summary dicts and
  levels of ``/diagnostics``;
- :class:`EstimatorPipeline` holds several, with common settings (the error estimator
  offline).

Each offers a sample at a time (``process_sample``, what the node calls per message) and a
block at a time (``process_block``, what the replay calls), with the same decisions and
counts; the statistics agree to rounding (a block is summed by a two-pass formula, single
samples by Welford's update). :meth:`EstimatorInput.process_block` takes the usual block
(every sample good, after the first) by a short path with the general path's counts and
settling, because the replay calls it once per input and publication (the module notes of
:mod:`gyro_nodes.core.stats`).
"""

import fnmatch

import numpy as np

from ..core.errors import InfiniteVarianceError, ParameterError
from ..core.instruments import MODELS, make_instrument
from ..core.stats import REASONS, ChannelStatistics, CountWindow, SampleGate, lag1_limit
from .channels import (
    HEALTH_DEFAULTS,
    REJECT_KEYS,
    STAT_FIELDS,
    add_sampling,
    channel_level,
    channel_theory,
    check_health,
    is_given,
    parse_limits,
    summary_status,
)
from .channels import float_or_nan as _num
from .identified import add_predicted, predicted_level
from .validate import check_positions, topic_tokens

__all__ = ['EstimatorInput', 'EstimatorPipeline']

_NAN = float('nan')
_GAP = REASONS.index('gap')


def _nolog(level, text, throttle=False):
    pass


class EstimatorInput:
    """One instrument output in the error estimator: gate, settling, statistics, theory.

    Parameters
    ----------
    label : str
        Prefix of the status names, ``<label>/<channel>`` (the input topic without its
        ``/output`` suffix, e.g. ``roitenberg/gyrostabilizer``).
    instrument_node : str, optional
        The instrument's node (the ``hardware_id`` of its statuses).
    window_s, max_gap_s, settle_s, batch_factor : float
        The error estimator's parameters of these names.
    stale_s, warn_rejected_share, error_rejected_share : float
        The health parameters (:data:`HEALTH_DEFAULTS`, :func:`check_health`).
    log : callable, optional
        As for :class:`InstrumentPipeline`.

    Attributes
    ----------
    counts : dict
        ``received``, ``ok`` (into the statistics), ``settling`` (good samples left out
        after a start), the rejections :data:`REJECT_KEYS`, and ``bad_roll_params``
        (``roll/params`` records refused, :meth:`bad_roll`).
    last_good_ns, last_seen_ns : int or None
        Stamp of the last sample that passed the gate, and the latest stamp seen.
    last_rejection : str
        Why the last rejected message was rejected ('' before any).
    theory : dict
        :func:`channel_theory` of the current model, parameters and roll ({} while any
        is unknown).
    stats : dict
        channel -> :class:`ChannelStatistics`; they restart whenever the theory changes.
    restarts : int
        Gaps seen.
    """

    def __init__(self, label, instrument_node='', *, window_s=600.0, max_gap_s=1.0,
                 settle_s=0.0, batch_factor=20.0, stale_s=HEALTH_DEFAULTS['stale_s'],
                 warn_rejected_share=HEALTH_DEFAULTS['warn_rejected_share'],
                 error_rejected_share=HEALTH_DEFAULTS['error_rejected_share'], log=None):
        self.health = check_health({'stale_s': stale_s,
                                    'warn_rejected_share': warn_rejected_share,
                                    'error_rejected_share': error_rejected_share})
        self.label = label
        self.instrument_node = instrument_node
        self.log = log or _nolog
        self.window_s = float(window_s)
        self.max_gap_s = float(max_gap_s)
        self.batch_factor = float(batch_factor)
        self.settle_ns = int(round(float(settle_s) * 1e9))
        self.model = None
        self.values = None            # the instrument's parameters
        self.roll_info = None         # an object with .roll and .dt_s (RollInfo)
        self.channels = None          # names, from the model (or the first message)
        self.channel_bytes = None
        self.theory = {}
        self.theory_error = None
        self.rate_derived = False     # the instrument derives the rate (set_rate_derived)
        self._theory_inst = None
        self.stats = {}
        self.t_ref = None
        self.counts = dict.fromkeys(('received', 'ok', 'settling') + REJECT_KEYS
                                    + ('bad_roll_params',), 0)
        self.tokens = None            # channel -> topic name token (validate.topic_tokens)
        self.last_good_ns = None
        self.last_rejection = ''
        self.roll_error = None        # why the last roll/params record was refused
        self._health = CountWindow(self.window_s)
        self._settle_until = None
        self.restarts = 0
        self.resets = 0
        self.gate = None
        self._make_gate()
        self.predicted = None             # channel -> predict() row, from roll/identified
        self.limits_on_predicted = False
        self._rule_cache = None           # see _rules

    # -- configuration ------------------------------------------------------------------
    def _make_gate(self):
        dt = None if self.roll_info is None else self.roll_info.dt_s
        max_gap = self.max_gap_s
        if dt is not None and max_gap <= 1.5 * dt:
            max_gap = 2.0 * dt
        gate = SampleGate(max_gap, expected_dt_s=dt)
        if self.gate is not None:
            gate.counts = self.gate.counts
            gate.missed = self.gate.missed
        self.gate = gate

    def set_model(self, model, values=None):
        """The instrument's model (its channels) and, if known, its parameters."""
        if model not in MODELS:
            raise ParameterError('model', model, f'must be one of {", ".join(MODELS)}')
        self.model = model
        self.set_channels(MODELS[model].channels)
        if values is not None:
            self.set_values(values)

    def set_values(self, values):
        """The instrument's parameters (nan: not given); the theory is recomputed."""
        self.values = dict(values)
        self.update_theory()

    def change_values(self, changes):
        """Parameters changed at run time (``{name: value}``); returns whether any was ours."""
        if self.values is None:
            return False
        changed = False
        for name, value in changes.items():
            if name in self.values:
                self.values[name] = value
                changed = True
        if changed:
            self.update_theory()
        return changed

    def set_roll(self, info):
        """The roll the instrument follows (a :class:`RollInfo`)."""
        self.roll_error = None
        dt_changed = self.roll_info is None or self.roll_info.dt_s != info.dt_s
        self.roll_info = info
        if dt_changed:
            self._make_gate()
        self.update_theory()

    def set_channels(self, names):
        """The channel names; returns whether they changed (the statistics restart).

        Raises
        ------
        ValueError
            Names that cannot be mapped to distinct topic name tokens
            (:func:`gyro_nodes.pipeline.validate.topic_tokens`): nothing is changed.
        """
        names = tuple(names)
        if self.channels == names:
            return False
        self.tokens = topic_tokens(names)
        self.channels = names
        self.channel_bytes = tuple(n.encode() for n in names)
        self.stats = {}
        self._reset_stats()
        return True

    def update_theory(self):
        """Recompute the theory from the model, its parameters and the roll (if all known);
        the statistics restart with the batches of the new theory."""
        if self.model is None or self.values is None or self.roll_info is None:
            return
        given = {k: v for k, v in self.values.items() if is_given(v)}
        try:
            inst = make_instrument(self.model, given)
            self.theory = channel_theory(self.roll_info.roll, inst, self.batch_factor,
                                         dt_s=self.roll_info.dt_s,
                                         rate_derived=self.rate_derived)
            self._theory_inst = inst
            self.theory_error = None
        except (ParameterError, InfiniteVarianceError, ArithmeticError) as e:
            self.theory = {}
            self.theory_error = str(e)
            self.log('warning', f'{self.label}: no theory: {e}', False)
        self._reset_stats()

    def set_rate_derived(self, derived):
        """Whether the instrument derives the roll's rate from its angles (its input gives
        no rate: the instrument's ``rate_derived`` count). The theory's sampled path
        (``sampled_std``, ``sampling_note``) follows; the statistics do not restart (the
        samples are the same, only what they are compared with changes)."""
        derived = bool(derived)
        if derived == self.rate_derived:
            return
        self.rate_derived = derived
        dt = None if self.roll_info is None else self.roll_info.dt_s
        if (self.theory and self._theory_inst is not None and dt is not None
                and self.roll_info.roll.is_random):
            add_sampling(self.theory, self.roll_info.roll, self._theory_inst, dt, derived)

    def _reset_stats(self):
        if self.channels is None:
            return
        dt = None if self.roll_info is None else self.roll_info.dt_s
        for ch in self.channels:
            batch = self.theory.get(ch, {}).get('batch_s')
            tau_bias = self.theory.get(ch, {}).get('tau_bias_s')
            try:
                self.stats[ch] = ChannelStatistics(self.window_s, batch_s=batch, dt_s=dt,
                                                   tau_bias_s=tau_bias)
            except ParameterError:
                self.stats[ch] = ChannelStatistics(self.window_s, batch_s=None)
        self.resets += 1

    # -- samples ------------------------------------------------------------------------
    def reject(self, why, t_ns):
        """Count a message that does not enter the statistics (``why`` in REJECT_KEYS)."""
        self.counts[why] += 1
        self.log('warning', f'{self.label}: sample at {t_ns} ns rejected ({why}); rejected so '
                 f'far: {self.rejected}', True)

    def malformed(self, t_ns=None, reason='not decodable'):
        """Count a message that could not be decoded, or whose names are not the channels
        (``reason`` says why)."""
        self.counts['received'] += 1
        self.last_rejection = f'malformed: {reason}'
        self._health.add(t_ns, bad=1)
        self.counts['malformed'] += 1
        self.log('warning', f'{self.label}: message at {t_ns} ns rejected (malformed: '
                 f'{reason}); rejected so far: {self.rejected}', True)

    def bad_roll(self, reason):
        """Count a ``roll/params`` record that was refused (the roll in use is kept)."""
        self.counts['bad_roll_params'] += 1
        self.roll_error = str(reason)

    def accept_message(self, t_ns, names, values):
        """Check a decoded JointState against the channels; True if it may be processed.

        The first message gives the channels while the model is unknown; its names must map
        to distinct topic tokens. A message whose names are not the channels, or whose
        positions are not one per name, is malformed: counted, and none of its values used.

        Parameters
        ----------
        t_ns : int
        names : sequence of bytes
            The UTF-8 names, as decoded from CDR.
        values : sequence of float
        """
        names = tuple(names)
        if self.channels is None:
            try:
                self.set_channels(n.decode('utf-8') for n in names)
            except (UnicodeDecodeError, ValueError) as e:
                self.malformed(t_ns, f'channel names refused: {e}')
                return False
        if names != self.channel_bytes:
            shown = ', '.join(n.decode('utf-8', 'replace') for n in names)
            self.malformed(t_ns, f'names [{shown}] are not the channels '
                           f'[{", ".join(self.channels)}]')
            return False
        why = check_positions(self.channels, values)
        if why is not None:
            self.malformed(t_ns, why)
            return False
        return True

    def process_sample(self, t_ns, values):
        """One output sample (stamp, the channels' values in order)."""
        counts = self.counts
        counts['received'] += 1
        verdict = self.gate.check(t_ns, values)
        if verdict != 'ok':
            if verdict == 'gap':
                self.restarts += 1
                self._settle_until = t_ns + self.settle_ns
                self.last_good_ns = t_ns
            self._health.add(t_ns, bad=1)
            self.last_rejection = verdict
            self.reject(verdict, t_ns)
            return
        self.last_good_ns = t_ns
        self._health.add(t_ns, good=1)
        if self._settle_until is None:
            self._settle_until = t_ns + self.settle_ns
        if t_ns < self._settle_until:
            counts['settling'] += 1
            return
        counts['ok'] += 1
        if self.t_ref is None:
            self.t_ref = t_ns
        t_s = (t_ns - self.t_ref) * 1e-9
        stats = self.stats
        for ch, x in zip(self.channels, values):
            stats[ch].update(t_s, x)

    def process_block(self, t_ns, values):
        """A block of output samples, as :meth:`process_sample` on each in turn.

        Parameters
        ----------
        t_ns : ndarray (N,) of int
        values : ndarray (N, p)
            In :attr:`channels` order.
        """
        t = np.asarray(t_ns).astype(np.int64, copy=False)
        Y = np.asarray(values, dtype=float)
        N = t.size
        if self.channels is None or Y.shape != (N, len(self.channels)):
            raise ValueError(f'values should be ({N}, {len(self.channels or ())}), one '
                             f'column per channel, got {Y.shape}')
        if N == 0:
            return
        counts = self.counts
        counts['received'] += N
        usual = self._settle_until is not None and self.gate.accept_usual(t, Y)
        if not usual:
            ok, codes = self.gate.check_block(t, Y)
            usual = self._settle_until is not None and ok.all()
        if usual:
            # the usual block (every sample good, after the first): what the general path
            # below gives for it, in a few operations (the replay calls this once per
            # input and publication; the stamps of good samples increase)
            self._health.add_block(t, increasing=True)
            last = int(t[-1])
            self.last_good_ns = last if self.last_good_ns is None else max(last,
                                                                           self.last_good_ns)
            k = (0 if int(t[0]) >= self._settle_until
                 else int(np.searchsorted(t, self._settle_until, 'left')))
            counts['settling'] += k
            counts['ok'] += N - k
            if k < N:
                self._accept(t[k:], Y[k:])
            return
        passed = ok | (codes == _GAP)
        self._health.add_block(t, ok)
        if passed.any():
            last = int(t[np.flatnonzero(passed)[-1]])
            self.last_good_ns = last if self.last_good_ns is None else max(last,
                                                                           self.last_good_ns)
        if not ok.all():
            self.last_rejection = REASONS[int(codes[np.flatnonzero(~ok)[-1]])]
        tally = np.bincount(codes, minlength=len(REASONS))
        for code, name in enumerate(REASONS[1:], 1):
            if tally[code]:
                counts[name] += int(tally[code])
        rejected = np.flatnonzero(~ok)
        if rejected.size:
            first = int(rejected[0])
            self.log('warning', f'{self.label}: sample at {int(t[first])} ns rejected '
                     f'({REASONS[codes[first]]}); rejected so far: {self.rejected}', True)
        events = codes == _GAP
        self.restarts += int(events.sum())
        ok_idx = np.flatnonzero(ok)
        if self._settle_until is None and ok_idx.size:
            f = int(ok_idx[0])
            if not events[:f].any():
                events[f] = True
        last = np.maximum.accumulate(np.where(events, np.arange(N), -1))
        until = np.where(last >= 0, t[np.maximum(last, 0)] + self.settle_ns,
                         self._settle_until if self._settle_until is not None else 0)
        if last[-1] >= 0:
            self._settle_until = int(t[last[-1]]) + self.settle_ns
        settling = ok & (t < until)
        accepted = ok & ~settling
        counts['settling'] += int(settling.sum())
        n_ok = int(accepted.sum())
        counts['ok'] += n_ok
        if n_ok:
            self._accept(t[accepted], Y[accepted])

    def _accept(self, ta, Ya):
        """Samples that enter the statistics (stamps ``ta``, values ``Ya``): passed by the
        gate, so finite and in stamp order (``ChannelStatistics.add_checked``)."""
        if self.t_ref is None:
            self.t_ref = int(ta[0])
        t_s = (ta - self.t_ref) * 1e-9
        for j, ch in enumerate(self.channels):
            self.stats[ch].add_checked(t_s, Ya[:, j])

    @property
    def rejected(self):
        return sum(self.counts[k] for k in REJECT_KEYS)

    # -- results ------------------------------------------------------------------------
    @property
    def last_seen_ns(self):
        return self._health.present_ns

    def summaries(self, limits, now_ns=None):
        """``{status name: dict}`` of every channel (keys: see the error estimator node).

        ``now_ns``: the present (default: the latest stamp seen on this input; never
        earlier than it). The window statistics, the rejected share and the age of the
        last good sample are taken at the present.
        """
        out = {}
        seen = self._health.present_ns
        now = seen if now_ns is None else (int(now_ns) if seen is None
                                           else max(int(now_ns), seen))
        now_s = None if now is None or self.t_ref is None else (now - self.t_ref) * 1e-9
        good, bad = self._health.counts(now)
        share = bad / (good + bad) if good + bad else _NAN
        age = (_NAN if now is None or self.last_good_ns is None
               else max(0.0, (now - self.last_good_ns) * 1e-9))
        health = self.health
        counts = self.counts
        # what every channel of the input shares, once per call
        rejected = self.rejected
        rejected_by = {f'rejected_{k}': counts[k] for k in REJECT_KEYS}
        if self.channels is None and counts['received']:
            # nothing usable has arrived (e.g. channel names that cannot be topic tokens):
            # one status for the input, so that the refusal is visible
            d = dict.fromkeys(STAT_FIELDS, _NAN)
            d.update({'samples': 0, 'rejected': rejected, **rejected_by,
                      'window_rejected_share': share, 'instrument': self.instrument_node,
                      'last_rejection': self.last_rejection, 'level': 2,
                      'message': f'no message usable: {self.last_rejection}'})
            out[self.label] = d
        limits, rules = self._rules(limits)
        for ch in self.channels or ():
            name = f'{self.label}/{ch}'
            s = self.stats[ch].summary(now_s)
            th = self.theory.get(ch, {})
            w = s['window']
            rule = rules.get(name)
            if rule is None:
                rule = rules[name] = next((r for p, r in limits
                                           if fnmatch.fnmatchcase(name, p)), {})
            ci_v = s['ci95_variance'] or (None, None)
            ci_m = s['ci95_mean'] or (None, None)
            wci = w['ci95_variance'] or (None, None)
            t_std = th.get('std')
            d = {
                'samples': s['samples'], 'rejected': rejected, **rejected_by,
                'restarts': self.restarts, 'settling': counts['settling'],
                'missed': self.gate.missed,
                'mean': _num(s['mean']), 'variance': _num(s['variance']),
                'std': _num(s['std']),
                'ci95_mean_low': _num(ci_m[0]), 'ci95_mean_high': _num(ci_m[1]),
                'ci95_variance_low': _num(ci_v[0]), 'ci95_variance_high': _num(ci_v[1]),
                'n_eff': _num(s['n_eff']), 'batches': s['batches'],
                'batch_s': _num(s['batch_s']),
                'window_samples': w['samples'], 'window_mean': _num(w['mean']),
                'window_std': _num(w['std']),
                'window_ci95_variance_low': _num(wci[0]),
                'window_ci95_variance_high': _num(wci[1]),
                'theory_mean': _num(th.get('mean')),
                'theory_variance': _num(th.get('variance')), 'theory_std': _num(t_std),
                'sampled_theory_std': _num(th.get('sampled_std')),
                'sampling_note': th.get('sampling_note') or '',
                'std_ratio': (s['std'] / t_std if s['std'] is not None and t_std
                              else _NAN),
                'warn_std': _num(rule.get('warn_std')),
                'error_std': _num(rule.get('error_std')),
                'model': self.model or '', 'instrument': self.instrument_node,
                'roll': '' if self.roll_info is None else self.roll_info.roll.form,
                'batch_lag1': _num(s['batch_lag1']),
                'batch_lag1_limit': (lag1_limit(s['batches']) if s['batches'] >= 2
                                     else _NAN),
                'batch_auto': float(s['batch_auto']),
                'tau_bias_s': _num(th.get('tau_bias_s')),
                'ci95_check': ('none' if s['ci95_variance'] is None
                               else 'lag1' if s['batch_lag1_ok'] is False
                               else 'auto' if s['batch_auto'] else 'ok'),
                'window_received': good + bad, 'window_rejected': bad,
                'window_rejected_share': share, 'good_age_s': age,
                'stale_s': health['stale_s'],
                'warn_rejected_share': health['warn_rejected_share'],
                'error_rejected_share': health['error_rejected_share'],
                'rejected_bad_roll_params': counts['bad_roll_params'],
                'roll_error': self.roll_error or '',
                'last_rejection': self.last_rejection,
                'topic_token': self.tokens.get(ch, '') if self.tokens else '',
            }
            th = add_predicted(d, (self.predicted or {}).get(ch), self.roll_info) or th
            level, message = channel_level(d, th, self.theory_error)
            level, message = predicted_level(d, level, message, self.limits_on_predicted)
            d['level'], d['message'] = level, message
            out[name] = d
        return out

    def _rules(self, limits):
        """``(limits, rules)``: the ``limits`` (:func:`parse_limits`) as a list, and
        ``{status name: rule}``, filled by :meth:`summaries` with each channel's first
        match; kept while the limits are equal, so that the patterns are not matched again
        at every publication."""
        limits = list(limits)
        if self._rule_cache is None or self._rule_cache[0] != limits:
            self._rule_cache = (limits, {})
        return self._rule_cache


class EstimatorPipeline:
    """Several :class:`EstimatorInput` with common settings: the error estimator offline.

    Parameters
    ----------
    window_s, max_gap_s, settle_s, batch_factor : float
        The error estimator's parameters.
    limits : sequence of str
        Its ``limits`` entries (:func:`parse_limits`).
    log : callable, optional
    **health
        ``stale_s``, ``warn_rejected_share``, ``error_rejected_share`` (:func:`check_health`).
    """

    def __init__(self, window_s=600.0, max_gap_s=1.0, settle_s=0.0, batch_factor=20.0,
                 limits=(), log=None, **health):
        ChannelStatistics(window_s)                 # refuses a bad window
        unknown = sorted(set(health) - set(HEALTH_DEFAULTS))
        if unknown:
            raise TypeError(f'unknown keyword {unknown[0]!r}')
        checked = check_health({**health, 'batch_factor': batch_factor})
        self.settings = {'window_s': float(window_s), 'max_gap_s': float(max_gap_s),
                         'settle_s': float(settle_s), **checked}
        self.limits = parse_limits(limits)
        self.log = log
        self.inputs = {}

    def add_input(self, label, instrument_node=''):
        """A new input; returns its :class:`EstimatorInput`."""
        if label in self.inputs:
            raise ValueError(f'input {label!r} is there already')
        inp = EstimatorInput(label, instrument_node, log=self.log, **self.settings)
        self.inputs[label] = inp
        return inp

    def summaries(self, now_ns=None):
        """``{'<label>/<channel>': dict}`` of every channel (at ``now_ns``: see
        :meth:`EstimatorInput.summaries`)."""
        out = {}
        for inp in self.inputs.values():
            out.update(inp.summaries(self.limits, now_ns))
        return out

    def statuses(self, summaries=None):
        """The :func:`summary_status` tuples of every channel, in order."""
        summaries = self.summaries() if summaries is None else summaries
        return [summary_status(name, d) for name, d in summaries.items()]
