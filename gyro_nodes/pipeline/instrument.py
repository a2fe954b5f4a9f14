"""What the instrument node does, without rclpy: :class:`InstrumentPipeline`, the roll
samples of one instrument through the :class:`~gyro_nodes.core.stats.SampleGate` and the
:class:`~gyro_nodes.core.simulate.SampledSimulation`, restarted after a gap or a lost
sample; the step from ``roll/params``, or from the first two stamps without it.

A sample at a time (``process_sample``, what the node calls per message) or a block at a
time (``process_block``, what the replay calls), with the same decisions and counts; the
outputs of a block are bitwise those of its samples one by one (the compiled pass,
:class:`~gyro_nodes.core.kernel.CompiledPass`, does not depend on how its input is cut).

**A roll without its rate.** A motion sensor that sends only attitudes (a Seapath's
``$PSXN,23`` without ``$PSXN,24``, a gyrocompass's ``$HEHDT``) gives an angle whose rate is
not provided (REP-145: ``angular_velocity_covariance[0] = -1``). The instruments need the
rate (the Hermite reconstruction between samples, and the channels that respond to it), so
the pipeline derives it, causally and the same way in both paths: at each sample the
derivative of the cubic through the last four angles of the run,
``(11 a_k - 18 a_(k-1) + 9 a_(k-2) - 2 a_(k-3)) / (6 dt)``, the slope at the newest point of
the curve that the Lagrange reconstruction interpolates (its error ``(w dt)^3 / 4`` relative
at the angular frequency ``w``: 3e-5 for a 10 s roll at 10 Hz, 3 % at 2 Hz). The first three
samples of each run only start it (``priming``); every output made so is counted
(``rate_derived``) and the node's status says so.
"""

import math

import numpy as np

from ..core.errors import InfiniteVarianceError, ParameterError
from ..core.simulate import SampledSimulation
from ..core.stats import REASONS, SampleGate
from .roll_info import base_of

__all__ = ['InstrumentPipeline', 'INSTRUMENT_COUNTS']

_GAP = REASONS.index('gap')

#: Counters of :class:`InstrumentPipeline` (and of the instrument node).
INSTRUMENT_COUNTS = ('received', 'processed', 'nonfinite', 'out_of_order', 'duplicate', 'gap',
                     'missed', 'unsupported', 'malformed', 'restarts', 'bad_roll_params',
                     'rate_derived', 'priming')

#: Angles a derived rate needs before the sample (module notes).
_PRIMING = 3


def _derived_rate(a0, a1, a2, a3, dt):
    """The slope at ``a0`` of the cubic through ``a3, a2, a1, a0`` (oldest first) at step
    ``dt``; scalars or arrays alike, the same operations in the same order (bitwise the same
    in both paths)."""
    return (11.0 * a0 - 18.0 * a1 + 9.0 * a2 - 2.0 * a3) / (6.0 * dt)


def _nolog(level, text, throttle=False):
    pass


class InstrumentPipeline:
    """One instrument driven by stamped roll samples: what the instrument node does.

    Parameters
    ----------
    instrument : Instrument
        A model of :mod:`gyro_nodes.core.instruments`.
    max_gap_s : float
        A stamp step longer than this is a gap: the sample is skipped and the simulator
        restarts from the next one.
    log : callable, optional
        ``log(level, text, throttle)`` with ``level`` ``'info'``, ``'warning'`` or
        ``'error'``; ``throttle`` says that the message may repeat at every sample.

    Attributes
    ----------
    counts : dict
        :data:`INSTRUMENT_COUNTS`: ``received``; ``processed``; the rejections of the gate
        (``nonfinite``, ``out_of_order``, ``duplicate``, ``gap``); ``missed`` (samples lost
        inside accepted steps); ``unsupported`` (samples the model cannot take, e.g. an
        angle-driven instrument under rate-form roll); ``malformed`` (counted by the
        caller's decoder, :meth:`malformed`); ``restarts``.
    dt_s : float or None
        The simulator's step: from :meth:`set_roll`, else from the first two stamps.
    unsupported_reason : str or None

    Notes
    -----
    Per sample, as MODELS.md and the instrument node's contract say: the gate rejects
    non-finite values, stamps out of order or repeated, and the first sample after a step
    longer than ``max_gap_s`` (which restarts the simulator); a step that hides lost samples
    (shorter than the gap limit, but more than the nominal step: the discretization assumes
    the nominal one) restarts the simulator at the sample after the hole. Without a step
    yet (no ``roll/params``), the first finite sample waits for the next one with a later
    stamp, whose distance is the step; then both are processed.
    """

    def __init__(self, instrument, max_gap_s=1.0, log=None):
        self.counts = dict.fromkeys(INSTRUMENT_COUNTS, 0)
        self.log = log or _nolog
        self.instrument = None
        self.channels = None
        self.roll = None
        self.dt_s = None
        self.unsupported_reason = None
        self._first = None         # (t_ns, angle, rate, tag) waiting for a second stamp
        self._hist = []            # the run's last angles, for a derived rate (oldest first)
        self._forget_simulators()
        self._gate = None
        self._max_gap_s = None
        self.configure(instrument, max_gap_s)

    # -- configuration ------------------------------------------------------------------
    @staticmethod
    def validate(instrument, max_gap_s, roll=None, dt_s=None):
        """Raise if the pipeline could not run ``instrument`` (under ``roll`` at ``dt_s``).

        The instrument must be one the sampled simulation can run (a compass with an
        undamped gyrosphere oscillation, ``zeta = 0``, has no stationary state), under the
        roll when it is known and the instrument is defined there.

        Raises
        ------
        ParameterError, InfiniteVarianceError
        """
        base = 'angle' if roll is None else base_of(roll)
        if not (base == 'rate' and instrument.input_kind == 'angle'):
            SampledSimulation(instrument, 0.01 if dt_s is None else dt_s, base=base,
                              roll=roll)
        max_gap_s = float(max_gap_s)
        if not (math.isfinite(max_gap_s) and max_gap_s > 0):
            raise ParameterError('max_gap_s', max_gap_s, 'must be a finite number > 0')

    def configure(self, instrument, max_gap_s):
        """Take a new instrument (or ``max_gap_s``): the simulator restarts."""
        max_gap_s = float(max_gap_s)
        if not (math.isfinite(max_gap_s) and max_gap_s > 0):
            raise ParameterError('max_gap_s', max_gap_s, 'must be a finite number > 0')
        self.instrument = instrument
        self.channels = instrument.channels
        self._max_gap_s = max_gap_s
        self._forget_simulators()
        if self.dt_s is not None:
            self._make_gate()

    def set_roll(self, roll, dt_s):
        """A new roll stream (a ``roll/params`` record): its step, and its law for the
        simulator's initial state (``roll`` may be None); restarts at the next sample."""
        self.roll = roll
        self._set_dt(float(dt_s))
        self._forget_simulators()   # a new stream: restart from its first sample
        if self._gate is not None:
            self._gate.reset()

    def _forget_simulators(self):
        """A new instrument or roll law: the next sample builds the simulator anew."""
        self._sim = None
        self._sim_key = None
        self._built = {}  # (base, dt) -> the simulator built for this law (_simulator)

    def _set_dt(self, dt):
        if self.dt_s != dt:
            self.dt_s = dt
            self._built = {}
            self._make_gate()

    def _make_gate(self):
        max_gap = self._max_gap_s
        if max_gap <= 1.5 * self.dt_s:
            max_gap = 2.0 * self.dt_s
            self.log('warning', f'max_gap_s = {self._max_gap_s} is not above the sample step '
                     f'{self.dt_s} s; using {max_gap} s', False)
        old = self._gate
        self._gate = SampleGate(max_gap, expected_dt_s=self.dt_s)
        if old is not None:
            self._gate.counts = old.counts
            self._gate.missed = old.missed

    @property
    def gate(self):
        """The :class:`SampleGate` (None until the step is known)."""
        return self._gate

    def _simulator(self, base):
        """The core simulator for ``base``, started on the first sample of a run.

        A run that starts again after a gap or lost samples, with the same instrument, roll
        law, base and step, takes the simulator built before, reset (its state and sample
        history forgotten: what a new one would be), instead of building it again: a build
        discretizes the instrument and, for the compass, computes its stationary theory
        (0.1-0.3 s), which a record with frequent gaps paid at each one.
        """
        key = (base, self.dt_s)
        if self._sim is not None and self._sim_key == key:
            return self._sim
        self._hist = []            # a run starts: a derived rate starts again
        sim = self._built.get(key)
        if sim is not None:
            sim.reset()
            self._sim = sim
        else:
            sim_base = 'angle' if base == 'derived' else base
            roll = self.roll if self.roll is not None and base_of(self.roll) == sim_base else None
            try:
                self._sim = SampledSimulation(self.instrument, self.dt_s, base=sim_base,
                                              roll=roll)
            except (ParameterError, InfiniteVarianceError) as e:
                self._sim = None
                self.unsupported_reason = str(e)
                return None
            self._built[key] = self._sim
        if self._sim_key is not None:
            self.counts['restarts'] += 1
        self._sim_key = key
        return self._sim

    # -- one sample ---------------------------------------------------------------------
    def malformed(self):
        """Count a message the caller could not decode."""
        self.counts['received'] += 1
        self.counts['malformed'] += 1

    def process_sample(self, t_ns, angle, rate, emit, tag=None, rate_given=True):
        """Process one roll sample; ``emit(t_ns, tag, outputs)`` for every output.

        Parameters
        ----------
        t_ns : int
            Stamp, nanoseconds.
        angle : float or None
            ``theta``; None in the rate form (the instrument is driven by the rate alone).
        rate : float
            ``theta'`` (``u`` in the rate form).
        emit : callable
            Called with the stamp, ``tag`` and the list of channel values of each output:
            usually once, never for a rejected sample, twice when the first two samples
            give the step.
        tag : object, optional
            Handed back to ``emit`` (the node passes the frame id).
        rate_given : bool, optional
            False where the input does not provide the rate (REP-145): with an angle, the
            rate is derived from the angles (module notes) and ``rate`` is ignored.
        """
        self.counts['received'] += 1
        derived = angle is not None and not rate_given
        values = (rate,) if angle is None else (angle,) if derived else (angle, rate)
        if self.dt_s is None:
            self._step_from_stamps(t_ns, angle, rate, tag, values, emit, derived)
            return
        self._sample(t_ns, angle, rate, tag, values, emit, derived)

    def _step_from_stamps(self, t_ns, angle, rate, tag, values, emit, derived):
        """No roll/params yet: the step is the first step between finite samples."""
        if not all(map(math.isfinite, values)):
            self.counts['nonfinite'] += 1
            return
        if self._first is None or t_ns <= self._first[0]:
            self._first = (t_ns, angle, rate, tag, values, derived)
            return
        first, self._first = self._first, None
        self._set_dt((t_ns - first[0]) * 1e-9)
        self.log('warning', f'no roll/params: sample step {self.dt_s} s from the stamps', False)
        self._sample(*first[:5], emit, first[5])
        self._sample(t_ns, angle, rate, tag, values, emit, derived)

    def _sample(self, t_ns, angle, rate, tag, values, emit, derived=False):
        counts = self.counts
        gate = self._gate
        missed = gate.missed
        verdict = gate.check(t_ns, values)
        if verdict != 'ok':
            counts[verdict] += 1
            if verdict == 'gap':
                self._sim = None
            self._warn_rejected(verdict, t_ns)
            return
        if gate.missed != missed:
            counts['missed'] = gate.missed
            self._sim = None                # the step was not the nominal one
        sim = self._simulator('rate' if angle is None else 'derived' if derived else 'angle')
        if sim is None:
            counts['unsupported'] += 1
            self.log('error', f'cannot simulate: {self.unsupported_reason}', True)
            return
        if derived:
            hist = self._hist
            if len(hist) < _PRIMING:
                hist.append(angle)
                counts['priming'] += 1
                return
            rate = _derived_rate(angle, hist[2], hist[1], hist[0], self.dt_s)
            del hist[0]
            hist.append(angle)
            counts['rate_derived'] += 1
        if angle is None:
            y = sim.process((rate,))[0]
        else:
            y = sim.process((angle,), (rate,))[0]
        counts['processed'] += 1
        emit(t_ns, tag, y.tolist())

    def _warn_rejected(self, verdict, t_ns):
        self.log('warning', f'sample at {t_ns} ns rejected: {verdict} (counts {self.counts})',
                 True)

    # -- a block of samples -------------------------------------------------------------
    def process_block(self, t_ns, rate, angle=None, rate_only=None, rate_unknown=None):
        """Process a block of roll samples, as :meth:`process_sample` on each in turn.

        Parameters
        ----------
        t_ns : ndarray (N,) of int
            Stamps, nanoseconds.
        rate : ndarray (N,)
        angle : ndarray (N,), optional
            None: every sample is rate-only (rate form).
        rate_only : ndarray (N,) of bool, optional
            The samples without an angle (REP-145 flag ``orientation_covariance[0] = -1``);
            default all False when ``angle`` is given.
        rate_unknown : ndarray (N,) of bool, optional
            The samples whose rate the input does not provide (``rate_given=False`` of
            :meth:`process_sample`); default all False.

        Returns
        -------
        index : ndarray (M,) of int
            The samples that gave an output, indices into the block, in order.
        outputs : ndarray (M, p)
            Their channel values, in :attr:`channels` order.
        """
        t = np.asarray(t_ns)
        if t.ndim != 1 or t.dtype.kind not in 'iu':
            raise ValueError(f't_ns should be (N,) integer nanoseconds, got {t.dtype} {t.shape}')
        t = t.astype(np.int64, copy=False)
        N = t.size
        r = np.asarray(rate, dtype=float).reshape(-1)
        if r.size != N:
            raise ValueError(f'rate should be ({N},), got {np.shape(rate)}')
        if angle is None:
            a = np.full(N, np.nan)
            only = np.ones(N, dtype=bool)
        else:
            a = np.asarray(angle, dtype=float).reshape(-1)
            if a.size != N:
                raise ValueError(f'angle should be ({N},), got {np.shape(angle)}')
            only = (np.zeros(N, dtype=bool) if rate_only is None
                    else np.asarray(rate_only, dtype=bool).reshape(-1))
            if only.size != N:
                raise ValueError(f'rate_only should be ({N},), got {np.shape(rate_only)}')
        unknown = (np.zeros(N, dtype=bool) if rate_unknown is None
                   else np.asarray(rate_unknown, dtype=bool).reshape(-1))
        if unknown.size != N:
            raise ValueError(f'rate_unknown should be ({N},), got {np.shape(rate_unknown)}')
        # the base of each sample: 0 angle and rate, 1 rate alone, 2 angle, rate derived
        code = np.where(only, 1, np.where(unknown, 2, 0))
        p = len(self.channels)
        index, blocks = [], []
        single = []

        def collect(t_out, i, y):
            single.append((i, y))

        i = 0
        while self.dt_s is None and i < N:     # the step from the first stamps
            self.process_sample(int(t[i]), None if only[i] else float(a[i]), float(r[i]),
                                collect, i, rate_given=not unknown[i])
            i += 1
        if single:
            index.append(np.array([s[0] for s in single], dtype=np.int64))
            blocks.append(np.array([s[1] for s in single], dtype=float).reshape(-1, p))
        while i < N:
            change = np.flatnonzero(code[i:] != code[i])
            j = N if change.size == 0 else i + int(change[0])
            k, y = self._run(t[i:j], a[i:j], r[i:j], ('angle', 'rate', 'derived')[code[i]])
            index.append(k + i)
            blocks.append(y)
            i = j
        if not index:
            return np.zeros(0, dtype=np.int64), np.zeros((0, p))
        return np.concatenate(index), np.concatenate(blocks).reshape(-1, p)

    def _run(self, t, a, r, base):
        """A run of samples of one base; returns (indices, outputs)."""
        counts = self.counts
        n = t.size
        p = len(self.channels)
        counts['received'] += n
        values = r if base == 'rate' else a if base == 'derived' else np.column_stack([a, r])
        gate = self._gate
        missed0 = gate.missed
        ok, codes, lost = gate.check_block(t, values, return_lost=True)
        tally = np.bincount(codes, minlength=len(REASONS))
        for code, name in enumerate(REASONS[1:], 1):
            counts[name] += int(tally[code])
        if gate.missed != missed0:
            counts['missed'] = gate.missed
        rejected = np.flatnonzero(~ok)
        if rejected.size:
            first = int(rejected[0])
            self._warn_rejected(REASONS[codes[first]], int(t[first]))
        is_gap = codes == _GAP
        ok_idx = np.flatnonzero(ok)
        if ok_idx.size == 0:
            if is_gap.any():
                self._sim = None
            return np.zeros(0, dtype=np.int64), np.zeros((0, p))
        gaps = np.cumsum(is_gap)
        gaps_before = gaps[ok_idx] - np.concatenate([[0], gaps[ok_idx[:-1]]])
        restart = (lost[ok_idx] > 0) | (gaps_before > 0)
        starts = np.flatnonzero(restart)
        if starts.size == 0 or starts[0] != 0:
            starts = np.concatenate([[0], starts])
        bounds = np.append(starts, ok_idx.size)
        out_idx, out_y = [], []
        for s, e in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
            if restart[s]:
                self._sim = None
            seg = ok_idx[s:e]
            sim = self._simulator(base)
            if sim is None:
                counts['unsupported'] += seg.size
                self.log('error', f'cannot simulate: {self.unsupported_reason}', True)
                continue
            if base == 'derived':
                seg, y = self._derived_run(sim, a[seg], seg)
                if not seg.size:
                    continue
            else:
                y = sim.process(r[seg]) if base == 'rate' else sim.process(a[seg], r[seg])
            counts['processed'] += seg.size
            out_idx.append(seg)
            out_y.append(y)
        if gaps[-1] > gaps[ok_idx[-1]]:       # a gap after the last output
            self._sim = None
        if not out_idx:
            return np.zeros(0, dtype=np.int64), np.zeros((0, p))
        return np.concatenate(out_idx), np.concatenate(out_y)

    def _derived_run(self, sim, a, seg):
        """A run of angles without their rate (module notes): the samples after the
        priming ones, with the rate derived as :meth:`process_sample` derives it; returns
        ``(seg of the outputs, outputs)``."""
        h = len(self._hist)
        ext = np.concatenate([np.asarray(self._hist, dtype=float), a])
        first = max(_PRIMING - h, 0)            # the first sample of ``a`` with a rate
        self.counts['priming'] += min(first, a.size)
        self._hist = ext[-_PRIMING:].tolist()
        if a.size <= first:
            return seg[:0], None
        n = ext.size
        rate = _derived_rate(ext[_PRIMING:], ext[_PRIMING - 1:n - 1], ext[_PRIMING - 2:n - 2],
                             ext[: n - _PRIMING], self.dt_s)[first + h - _PRIMING:]
        self.counts['rate_derived'] += a.size - first
        return seg[first:], sim.process(a[first:], rate)
