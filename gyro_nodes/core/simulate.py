"""Streaming simulation of an instrument under roll: the exact and the sampled paths.

*exact*: the roll shaping filter and the instrument form one augmented linear system,
discretized exactly (``Phi = expm(A dt)``, noise covariance by Van Loan's method): every
sample has the exact joint distribution of roll and outputs, whatever ``dt`` is. It is
the reference.

*sampled*: the instrument sees only roll samples, as a node does. Between samples the roll
is reconstructed as a cubic polynomial and the instrument is integrated exactly against
that cubic (``expm`` of the instrument augmented with the polynomial's derivative chain):

- ``hermite`` (angle form and harmonic roll; samples of ``theta`` and ``theta'``): the cubic
  Hermite interpolant of ``(theta, theta')`` at both ends of the step;
- ``lagrange`` (rate form; only the rate ``u`` is sampled): the cubic through the last four
  samples, used on the last interval (causal, no delay).

The gyrocompass's forcing ``K1 theta'' gamma`` is integrated over each step by parts
(:class:`_ProductForcing`), in both paths: with ``gamma = c_v theta' + g`` the step
integral is ``c_v [theta'^2/2] + [theta' g] - Int theta' g' dt``, the last term by the
trapezoid rule. Its expectation is exactly ``dt E[theta'' gamma]`` in the smooth-roll
(Stratonovich) sense of MODELS.md 2.4 at any step; the midpoint rule
``(gamma[k-1] + gamma[k]) / 2 * (theta'[k] - theta'[k-1])`` was measured to be biased by
O(dt). The result enters the compass as a constant forcing over the step.

A spectrum roll (K components) takes two roll states per component in the exact path, and
``theta, theta'`` are their sums; the sampled path sees only those sums, as a node does.
Neither path includes the roll's measurement noise (``noise_variance``), which is the IMU's.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_discrete_lyapunov

from .errors import InfiniteVarianceError, ParameterError
from .kernel import CompiledPass, ProductStage, ProductState, standard_normals
from .roll import (
    RollGenerator,
    check_simulable,
    exact_noise_discretization,
    scaled_eigh,
    scaled_sqrt,
)
from .theory import (
    AugmentedSystem,
    exact_discrete_residual,
    harmonic_response,
    stationary_stats,
    steady_state_map,
)

__all__ = ['SimBlock', 'ExactSimulation', 'SampledSimulation', 'simulate', 'hermite_map',
           'lagrange_map', 'sampled_path_variance', 'sampling_check', 'SAMPLING_TOLERANCE']

#: Relative difference of a channel's std on the sampled path from the continuous theory's
#: beyond which the sampling does not resolve the channel (:func:`sampling_check`); the
#: forecast's agreement (:data:`gyro_nodes.core.forecast.AGREEMENT`) is the same 1 %.
SAMPLING_TOLERANCE = 0.01


@dataclass
class SimBlock:
    """A block of simulated samples.

    Attributes
    ----------
    t : ndarray (N,)
        Sample times, s.
    roll : ndarray (N, 2)
        Roll state ``(r, r')``: ``(theta, theta')`` in the angle form and for harmonic roll,
        ``(u, u')`` in the rate form.
    outputs : ndarray (N, p)
        Instrument channels, in ``channels`` order.
    channels : tuple of str
    """

    t: np.ndarray
    roll: np.ndarray
    outputs: np.ndarray
    channels: tuple


def hermite_map(h):
    """Taylor coefficients ``(r, r', r'', r''')`` at the step start from
    ``(r0, r0', r1, r1')`` for the cubic Hermite interpolant over a step ``h``; (4, 4)."""
    return np.array([
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [-6.0 / h**2, -4.0 / h, 6.0 / h**2, -2.0 / h],
        [12.0 / h**3, 6.0 / h**2, -12.0 / h**3, 6.0 / h**2],
    ])


def lagrange_map(h):
    """Taylor coefficients at ``t[k-1]`` of the cubic through ``r[k-3..k]``; (4, 4)."""
    nodes = np.array([-2.0, -1.0, 0.0, 1.0]) * h
    V = np.vander(nodes, 4, increasing=True)       # r(tau_i) = sum_j a_j tau_i^j
    coef = np.linalg.inv(V)                         # a = coef @ samples
    fact = np.array([1.0, 1.0, 2.0, 6.0])           # r^(j)(0) = j! a_j
    return fact[:, None] * coef


def _polynomial_hold(A, b, h):
    """``(Ad, Gam)``: ``xi[k] = Ad xi[k-1] + Gam z`` for ``xi' = A xi + b r`` with ``r`` a cubic
    whose Taylor coefficients at the step start are ``z = (r, r', r'', r''')``."""
    n = A.shape[0]
    M = np.zeros((n + 4, n + 4))
    M[:n, :n] = A
    M[:n, n] = b
    M[n, n + 1] = M[n + 1, n + 2] = M[n + 2, n + 3] = 1.0
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]


def _zoh(A, B, h):
    """``(Ad, Bd)`` of ``x' = A x + B v`` with ``v`` constant over the step."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = B
    E = expm(M * h)
    return E[:n, :n], E[:n, n]


#: The step integral of the compass's product forcing: ``'by_parts'`` (see
#: :class:`_ProductForcing`). ``'left_point'``, the Ito product ``gamma[k-1] (theta'[k] -
#: theta'[k-1])``, is wrong for a smooth roll and is here only so that the tests can show
#: that they tell the two apart.
PRODUCT_RULE = 'by_parts'


class _ProductForcing:
    """Streaming integration of the compass forcing ``theta'' gamma`` by parts.

    With ``gamma = c_v theta' + g`` (``g`` has no ``theta'`` part, so ``g'`` carries no white
    noise), the step integral in the smooth-roll sense is

        Int theta'' gamma dt = c_v [theta'^2 / 2] + [theta' g] - Int theta' g' dt

    and the last integral (of continuous functions) is taken by the trapezoid rule. For a
    stationary input the expectation of this sum is exactly ``dt E[theta'' gamma]`` at any
    step, where the midpoint rule ``(gamma0 + gamma1)/2 (theta'1 - theta'0)`` has a bias of
    order ``dt``. The result enters the compass as a constant forcing over the step.

    The step integral ``J`` drives the instrument's own states through ``Bd / dt`` (the
    zero-order hold of the forcing over the step), inside the compiled pass
    (:class:`~.kernel.ProductStage`); ``offset`` is where the instrument's states start in
    the simulated state. This is the same as a separate system for the forced response
    because ``gamma`` does not feel the forcing (checked here): ``J`` never depends on
    itself. The response starts at its stationary mean, :attr:`x0`.
    """

    def __init__(self, pr, Bf, gi, dt, mean_forcing, c_v, n, offset, i_rate, i_g, i_gd):
        K = np.column_stack([np.linalg.matrix_power(pr.A, j) @ Bf for j in range(pr.order)])
        leak = np.abs(pr.C[gi] @ K).max()
        if leak > 1e-12 * np.abs(pr.C[gi]).max() * np.abs(K).max():
            raise ValueError('the product forcing reaches gamma, which it is made of; the '
                             'by-parts integration needs gamma free of it')
        _, Bd = _zoh(pr.A, Bf, dt)
        bJ = np.zeros(n)
        bJ[offset:offset + pr.order] = Bd / dt
        self.stage = ProductStage(bJ, float(c_v), float(dt), i_rate, i_g, i_gd, PRODUCT_RULE)
        self.x0 = np.zeros(n)
        self.x0[offset:offset + pr.order] = -np.linalg.solve(pr.A, Bf * mean_forcing)
        self.reset()

    def reset(self):
        """No sample seen."""
        self.state = ProductState()

    def first(self, rate, g, gd):
        """The first sample becomes the last one seen."""
        self.state.first(self.stage, rate, g, gd)


def _product_forcing(instrument, pr, dt, mean_forcing, c_v, n, offset, i_rate, i_g, i_gd):
    pf = instrument.product_forcing()
    if pf is None:
        return None
    Bf, gch = pf
    return _ProductForcing(pr, Bf, instrument.channel_index(gch), dt, mean_forcing, c_v, n,
                           offset, i_rate, i_g, i_gd)


#: Largest change of any output's stationary variance, relative to that variance, allowed
#: by dropping directions of a step's noise covariance (far below what any sample or the
#: 1e-9 agreement of the theory engine can resolve).
NOISE_DROP_RTOL = 1e-12


def _noise_factor(Phi, Qd, C, P):
    """A factor ``L`` (n, r) of the step's noise covariance, ``L L' = Qd``, with as few
    columns (normals per step) as the outputs allow.

    ``Qd`` of an integrated white noise is nearly singular: its eigenvalues run down from
    the roll's acceleration to the instrument's deepest integrals, some below the rounding
    of ``Qd`` itself (``n eps`` of the largest) or clipped from negative rounding. Those
    directions are dropped when the stationary covariance they drive changes no output's
    variance ``diag(C P C')`` by more than :data:`NOISE_DROP_RTOL` of it; otherwise all are
    kept. That covariance, ``sum_k Phi^k dQ Phi'^k``, is summed by doubling, a sum of
    positive semidefinite terms that rounds well even where ``Phi`` has poles within 1e-5
    of 1 (a direct Lyapunov solver can lose most of its digits there).
    """
    n = Qd.shape[0]
    d, w, V = scaled_eigh(Qd)
    L = d[:, None] * (V * np.sqrt(w))
    drop = w <= n * np.finfo(float).eps * w.max()
    if not drop.any():
        return L
    Vd = d[:, None] * V[:, drop]
    dS = _stationary_sum(Phi, (Vd * w[drop]) @ Vd.T)
    if dS is None:
        return L
    var = np.einsum('ij,jk,ik->i', C, P, C)
    dvar = np.abs(np.einsum('ij,jk,ik->i', C, dS, C))
    if np.all(dvar <= NOISE_DROP_RTOL * var):
        return np.ascontiguousarray(L[:, ~drop])
    return L


def _stationary_sum(Phi, Q, doublings=64):
    """``sum_{k >= 0} Phi^k Q Phi'^k`` by doubling (``S += A S A'``, ``A = A A``), or
    ``None`` when it does not settle (a pole on the unit circle)."""
    S, A = Q.copy(), Phi.copy()
    for _ in range(doublings):
        S_next = S + A @ S @ A.T
        A = A @ A
        if np.array_equal(S_next, S) or not np.all(np.isfinite(S_next)):
            break
        S = S_next
    if not (np.all(np.isfinite(S)) and np.max(np.abs(A)) < 1e-3):
        return None
    return 0.5 * (S + S.T)


def _refuse_undamped(instrument):
    if getattr(instrument, 'undamped', False):
        raise ParameterError('zeta', 0.0, 'an undamped gyrosphere oscillation has no '
                             'stationary state to simulate; give zeta > 0')


class ExactSimulation:
    """Exact streaming simulation of roll and instrument as one linear system.

    Parameters
    ----------
    roll : RollProcess
    instrument : Instrument
    dt : float
        Step, s.
    rng : numpy.random.Generator
    t0 : float
        Time of the first sample.

    Notes
    -----
    Irregular roll starts from the stationary distribution ``X[0] ~ N(0, P)``; regular roll
    starts on the steady-state manifold (Sylvester), so neither has a transient. The
    compass's product response starts at its stationary mean.
    """

    def __init__(self, roll, instrument, dt, rng=None, t0=0.0):
        _refuse_undamped(instrument)
        self.aug = aug = AugmentedSystem(roll, instrument)
        check_simulable(roll, aug.proper.order)
        if aug.infinite:
            ch, why = next(iter(aug.infinite.items()))
            raise InfiniteVarianceError(ch, why)
        self.dt = float(dt)
        if not self.dt > 0:
            raise ParameterError('dt', dt, 'must be > 0')
        self.rng = rng if rng is not None else np.random.default_rng()
        self.t0 = float(t0)
        self.channels = instrument.channels
        nr = aug.n_roll
        Cout = np.vstack([aug.roll_rows, aug.C])      # (theta, theta'), then the channels
        pf = instrument.product_forcing()
        c_v = 0.0
        if pf is not None:
            gamma = aug.C[instrument.channel_index(pf[1])]
            c_v = gamma[1]
            g = gamma - c_v * aug.roll_rows[1]        # g = gamma - c_v theta'
            Cout = np.vstack([Cout, g, g @ aug.A])
        p = self._p = len(self.channels)
        self.random = roll.is_random
        if self.random:
            Phi, Qd = exact_noise_discretization(aug.A, aug.G, self.dt)
            P = aug.covariance()
            self._L0 = scaled_sqrt(P)
            B = _noise_factor(Phi, Qd, Cout, P)
            mean_f = (stationary_stats(roll, instrument)['_derived'].get('E_product', 0.0)
                      if instrument.product_forcing() is not None else 0.0)
        else:
            Phi = expm(aug.A * self.dt)
            B = np.zeros((Phi.shape[0], 0))
            s0 = roll.harmonic_state(self.t0)
            M = steady_state_map(aug.A[:2, :2], aug.proper.A, aug.proper.b)
            self._x0 = np.concatenate([s0, M @ s0])
            mean_f = (harmonic_response(roll, instrument)['_derived']['E_product']
                      if instrument.product_forcing() is not None else 0.0)
        # the product stage takes theta' from output 1; the instrument's states follow the
        # roll's (two per component)
        self._prod = _product_forcing(instrument, aug.proper, self.dt, mean_f, c_v,
                                      Phi.shape[0], nr, 1, 2 + p, 3 + p)
        self.rec = CompiledPass(Phi, B, Cout,
                                product=self._prod.stage if self._prod is not None else None)
        self._x = None
        self._k = 0
        self._no_input = np.zeros(0)

    def next(self, n):
        """The next ``n`` samples as a :class:`SimBlock`."""
        n = int(n)
        t = self.t0 + self.dt * np.arange(self._k, self._k + n)
        p = self._p
        roll = np.empty((n, 2))
        out = np.empty((n, p))
        prod = self._prod
        if n:
            start = 0
            if self._x is None:
                if self.random:
                    self._x = self._L0 @ standard_normals(self.rng, self.rec.order)
                else:
                    self._x = np.array(self._x0, dtype=float)
                if prod is not None:
                    self._x += prod.x0
                y0 = self.rec.C @ self._x
                roll[0], out[0] = y0[:2], y0[2:2 + p]
                if prod is not None:
                    prod.first(y0[1], y0[2 + p], y0[3 + p])
                start = 1
            m = n - start
            if m:
                outs = ((roll[start:], 0, 2), (out[start:], 2, p))
                state = prod.state if prod is not None else None
                if self.random:
                    self.rec.run_noise(self.rng, self._x, m, outs, state)
                else:
                    self.rec.run_window(self._x, self._no_input, (), outs, state, N=m)
        self._k += n
        return SimBlock(t, roll, out, self.channels)


class SampledSimulation:
    """The instrument driven by roll samples only (the node's path), streaming.

    Parameters
    ----------
    instrument : Instrument
    dt : float
        Sample step, s.
    base : {'angle', 'rate'}
        What is sampled: ``theta`` and ``theta'`` (angle form, harmonic roll) or ``u`` only
        (rate form).
    reconstruction : {'hermite', 'lagrange'}, optional
        Default ``'hermite'`` for ``base='angle'``, ``'lagrange'`` for ``base='rate'``.
    roll : RollProcess, optional
        Used only to start the instrument state at its conditional mean given the first
        sample (irregular roll) or on the steady-state manifold (harmonic roll); zero state
        when omitted.
    """

    def __init__(self, instrument, dt, base='angle', reconstruction=None, roll=None):
        _refuse_undamped(instrument)
        if base not in ('angle', 'rate'):
            raise ParameterError('base', base, "must be 'angle' or 'rate'")
        self.instrument = instrument
        self.dt = float(dt)
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise ParameterError('dt', dt, 'must be a finite number > 0')
        self.base = base
        self.channels = instrument.channels
        self.reconstruction = reconstruction or ('hermite' if base == 'angle' else 'lagrange')
        if self.reconstruction not in ('hermite', 'lagrange'):
            raise ParameterError('reconstruction', reconstruction,
                                 "must be 'hermite' or 'lagrange'")
        if base == 'rate' and self.reconstruction == 'hermite':
            raise ParameterError('reconstruction', 'hermite', "needs u', which the rate form "
                                 "does not sample; use 'lagrange'")
        sys = instrument.system_for(base)
        pr = sys.proper()
        self.proper = pr
        for ch, name in enumerate(self.channels):
            order = pr.derivative_order(ch)
            if order >= 2:
                raise InfiniteVarianceError(name, f'needs the {order}-th derivative of the '
                                            'roll input, which samples do not provide')
            if order == 1 and self.reconstruction == 'lagrange':
                raise ParameterError('reconstruction', 'lagrange',
                                     f'{name} needs the derivative of the sampled input')
        Ad, Gam = _polynomial_hold(pr.A, pr.b, self.dt)
        Hm = hermite_map(self.dt) if self.reconstruction == 'hermite' else lagrange_map(self.dt)
        Bin = Gam @ Hm
        p = len(self.channels)
        Dd = np.zeros((p, 4))
        if self.reconstruction == 'hermite':      # stencil (r0, r0', r1, r1')
            Dd[:, 2] = pr.d[:, 0]
            Dd[:, 3] = pr.d[:, 1] if pr.d.shape[1] > 1 else 0.0
        else:                                     # stencil (r_{k-3}, r_{k-2}, r_{k-1}, r_k)
            Dd[:, 3] = pr.d[:, 0]
        C = pr.C
        self._c_v = 0.0
        pf = instrument.product_forcing()
        if pf is not None:
            # extra outputs g = gamma - c_v theta' and g' = C A xi + C b theta + d0 theta'
            gi = instrument.channel_index(pf[1])
            self._c_v = pr.d[gi, 1]
            cg = pr.C[gi]
            C = np.vstack([C, cg, cg @ pr.A])
            Dd = np.vstack([Dd, np.zeros((2, 4))])
            Dd[p, 2] = pr.d[gi, 0]
            Dd[p + 1, 2] = cg @ pr.b
            Dd[p + 1, 3] = pr.d[gi, 0]
        self._p = p
        self._D0 = Dd[:, 2:]
        self._init_map = np.zeros((pr.order, 2))
        mean_f = 0.0
        if roll is not None:
            if roll.is_random:
                aug = AugmentedSystem(roll, instrument)
                P = aug.covariance()
                nr, Rr = aug.n_roll, aug.roll_rows
                if base == 'angle':           # E[xi | theta, theta'] (sums of components)
                    self._init_map = (P[nr:] @ Rr.T) @ np.linalg.inv(Rr @ P @ Rr.T)
                else:
                    self._init_map[:, 0] = P[2:, 0] / P[0, 0]
                if instrument.product_forcing() is not None:
                    mean_f = stationary_stats(roll, instrument)['_derived']['E_product']
            else:
                F = roll.shaping_filter()[0]
                self._init_map = steady_state_map(F, pr.A, pr.b)
                if instrument.product_forcing() is not None:
                    mean_f = harmonic_response(roll, instrument)['_derived']['E_product']
        # the product stage takes the sampled theta' (-1) and adds to the channels (from 0)
        self._prod = _product_forcing(instrument, pr, self.dt, mean_f, self._c_v, pr.order, 0,
                                      -1, p, p + 1)
        self.rec = CompiledPass(Ad, Bin, C, Dd,
                                window=2 if self.reconstruction == 'hermite' else 1,
                                product=self._prod.stage if self._prod is not None else None)
        self.reset()

    def reset(self):
        """Forget the state and the sample history (after a gap in the input)."""
        self._x = None
        self._win = None
        if self._prod is not None:
            self._prod.reset()

    @property
    def started(self):
        return self._x is not None

    def process(self, r, rdot=None):
        """Outputs (N, p) for the next samples of the roll input.

        Parameters
        ----------
        r : array_like (N,)
            ``theta`` (base ``'angle'``) or ``u`` (base ``'rate'``).
        rdot : array_like (N,), optional
            ``theta'``; required for the Hermite reconstruction.
        """
        r = np.asarray(r, dtype=float).reshape(-1)
        N = r.size
        if self.reconstruction == 'hermite':
            if rdot is None:
                raise ParameterError('rdot', None, "the Hermite reconstruction needs theta'")
            rdot = np.asarray(rdot, dtype=float).reshape(-1)
            if rdot.size != N:
                raise ValueError(f'rdot should be ({N},), got {rdot.shape}')
        else:
            rdot = np.zeros(N) if rdot is None else np.asarray(rdot, dtype=float).reshape(-1)
        p = self._p
        out = np.empty((N, p))
        if N == 0:
            return out
        prod = self._prod
        start = 0
        if self._x is None:
            hermite = self.reconstruction == 'hermite'
            s0 = np.array([r[0], rdot[0]])
            self._x = self._init_map @ s0
            if prod is not None:
                self._x += prod.x0
            y0 = self.rec.C @ self._x + self._D0 @ (s0 if hermite else np.array([0.0, r[0]]))
            out[0] = y0[:p]
            # the stencil's window before the next sample: (r0, r0', r0, r0') for Hermite
            # (its first half is shifted out), r0 four times for Lagrange (the cubic through
            # the first samples starts flat)
            self._win = np.array([r[0], rdot[0]] * 2 if hermite else [r[0]] * 4)
            if prod is not None:
                prod.first(rdot[0], y0[p], y0[p + 1])
            start = 1
        if N > start:
            sigs = ((r[start:], rdot[start:]) if self.reconstruction == 'hermite'
                    else (r[start:],))
            self.rec.run_window(self._x, self._win, sigs, ((out[start:], 0, p),),
                                prod.state if prod is not None else None)
        return out


def simulate(roll, instrument, duration_s, rate_hz, rng, method='exact', block=1 << 18,
             burn_in_s=0.0):
    """Simulate ``duration_s`` of roll and instrument; yields :class:`SimBlock` chunks.

    ``method='sampled'`` generates the roll exactly and passes only its samples
    (``theta, theta'``, or ``u`` in the rate form) to :class:`SampledSimulation`. The first
    ``burn_in_s`` seconds are simulated and dropped.
    """
    dt = 1.0 / float(rate_hz)
    n_total = int(round(float(duration_s) * rate_hz))
    n_burn = int(round(float(burn_in_s) * rate_hz))
    if n_total <= 0:
        raise ParameterError('duration', duration_s, 'must give at least one sample')
    if method == 'exact':
        sim = ExactSimulation(roll, instrument, dt, rng)

        def step(n):
            return sim.next(n)
    elif method == 'sampled':
        gen = RollGenerator(roll, dt, rng)
        base = 'rate' if roll.form == 'rate' else 'angle'
        sam = SampledSimulation(instrument, dt, base=base, roll=roll)

        def step(n):
            t, x = gen.next(n)
            y = sam.process(x[:, 0], x[:, 1] if base == 'angle' else None)
            return SimBlock(t, x, y, instrument.channels)
    else:
        raise ParameterError('method', method, "must be 'exact' or 'sampled'")
    done = -n_burn
    while done < n_total:
        n = min(block, n_total - done) if done >= 0 else min(block, -done)
        b = step(n)
        if done >= 0:
            yield b
        done += n


def sampled_path_variance(roll, instrument, dt, reconstruction=None):
    """Exact stationary mean and variance of the sampled path's outputs, seed-free.

    The sampled path (:class:`SampledSimulation` fed by :class:`RollGenerator`) is itself a
    discrete-time linear system driven by white noise: the exact discrete roll
    ``x_r[k] = Phi_r x_r[k-1] + q[k]`` (MODELS.md 1.4), the reconstruction stencil built from
    its samples, and the instrument's recursion ``xi[k] = Ad xi[k-1] + Bin s[k]``,
    ``y[k] = C xi[k] + Dd s[k]``. With the joint state

        S[k] = (x_r[k], stencil memory, xi[k])
        memory = x_r[k-1] (Hermite: s[k] = (r[k-1], r'[k-1], r[k], r'[k]))
               = u[k-1], u[k-2], u[k-3] (Lagrange: s[k] = u[k-3..k])

    (``x_r`` has two states per component of a spectrum roll, ``r = R x_r``)
    ``S[k] = M S[k-1] + Nq q[k]`` and the stationary covariance solves the discrete
    Lyapunov equation ``Sigma = M Sigma M' + Nq Qd Nq'``. Its outputs' variances differ from
    :func:`~gyro_nodes.core.theory.stationary_stats` only by the error of the sampled path
    (reconstruction between samples), which this function therefore measures exactly.

    Parameters
    ----------
    roll : RollProcess
        Irregular roll (angle or rate form).
    instrument : Instrument
    dt : float
        Sample step, s.
    reconstruction : {'hermite', 'lagrange', 'derived'}, optional
        As in :class:`SampledSimulation` (default by the roll's form); ``'derived'``: the
        Hermite reconstruction on the angles and the rate that
        :class:`~gyro_nodes.pipeline.instrument.InstrumentPipeline` derives from them where
        the input does not provide it, ``(11 r[k] - 18 r[k-1] + 9 r[k-2] - 2 r[k-3]) / (6
        dt)`` (memory: the last four angles).

    Returns
    -------
    dict
        channel -> ``{'mean', 'variance', 'std', 'rounding'}``. The compass deviation,
        non-Gaussian through its product forcing, gets its exact mean (``K1 E[theta''
        gamma] / (U cos phi)`` with the sampled path's ``E[J] = -dt E[theta' g']``) and
        ``variance = None``. ``rounding`` bounds the absolute rounding error of the variance
        (of the mean where ``variance`` is None): ``2 u N |y| |Sigma| |y'|`` of the quadratic
        form read off the refined ``Sigma`` (``N`` its size, ``u`` the unit roundoff).

    Raises
    ------
    ParameterError
        For harmonic roll, or what :class:`SampledSimulation` refuses.
    """
    if not roll.is_random:
        raise ParameterError('form', roll.form, 'sampled_path_variance needs irregular roll')
    base = 'rate' if roll.form == 'rate' else 'angle'
    derived = reconstruction == 'derived'
    if derived and base == 'rate':
        raise ParameterError('reconstruction', 'derived', 'needs the angle form')
    sam = SampledSimulation(instrument, dt, base=base,
                            reconstruction='hermite' if derived else reconstruction)
    rec = sam.rec
    n = rec.order
    Phi_r, Qd = roll.discretization(sam.dt)
    R = roll.output_rows()                          # (r, r') = R x_r
    nr = R.shape[1]
    hermite = sam.reconstruction == 'hermite' and not derived
    nm = 2 if hermite else 4 if derived else 3      # memory size
    N = nr + nm + n
    M = np.zeros((N, N))
    Nq = np.zeros((N, nr))
    M[:nr, :nr] = Phi_r
    Nq[:nr] = np.eye(nr)
    # stencil s[k] = Sx S[k-1] + Sq q[k]
    Sx = np.zeros((4, N))
    Sq = np.zeros((4, nr))
    m0 = nr                                         # where the memory starts
    c = np.array([11.0, -18.0, 9.0, -2.0]) / (6.0 * sam.dt)   # the derived rate's weights
    if hermite:
        M[m0:m0 + 2, :nr] = R                       # memory := (r, r')[k-1]
        Sx[:2, :nr] = R
        Sx[2:, :nr] = R @ Phi_r
        Sq[2:] = R
    elif derived:
        # S[k-1] holds x_r[k-1] (r[k-1] = R0 x_r) and the memory r[k-2], r[k-3], r[k-4],
        # r[k-5]; the stencil (r[k-1], D[k-1], r[k], D[k]) with D[j] = c . r[j..j-3]
        M[m0, :nr] = R[0]                           # memory := r[k-1], r[k-2], r[k-3], r[k-4]
        M[m0 + 1, m0] = M[m0 + 2, m0 + 1] = M[m0 + 3, m0 + 2] = 1.0
        Sx[0, :nr] = R[0]
        Sx[1, :nr] = c[0] * R[0]
        Sx[1, m0:m0 + 3] = c[1:]
        Sx[2, :nr] = R[0] @ Phi_r
        Sq[2] = R[0]
        Sx[3, :nr] = c[0] * (R[0] @ Phi_r) + c[1] * R[0]
        Sx[3, m0:m0 + 2] = c[2:]
        Sq[3] = c[0] * R[0]
    else:
        M[m0, :nr] = R[0]                           # u[k-1] := e1 x_r[k-1]
        M[m0 + 1, m0] = 1.0                         # u[k-2] := old u[k-1]
        M[m0 + 2, m0 + 1] = 1.0                     # u[k-3] := old u[k-2]
        Sx[0, m0 + 1] = 1.0                         # u[k-3] = old u[k-2]
        Sx[1, m0] = 1.0                             # u[k-2] = old u[k-1]
        Sx[2, :nr] = R[0]                           # u[k-1] = e1 x_r[k-1]
        Sx[3, :nr] = R[0] @ Phi_r                   # u[k] = e1 x_r[k]
        Sq[3] = R[0]
    i0 = nr + nm
    M[i0:, i0:] = rec.Phi
    M[i0:] += rec.Bin @ Sx
    Nq[i0:] = rec.Bin @ Sq
    Sigma = _refined_discrete_lyapunov(M, Nq @ Qd @ Nq.T)
    # outputs and the stencil as rows of S[k]: s[k] in terms of S[k] itself
    Sk = np.zeros((4, N))
    if hermite:
        Sk[:2, m0:m0 + 2] = np.eye(2)               # (r, r')[k-1] = memory
        Sk[2:, :nr] = R                             # (r, r')[k] = R x_r[k]
    elif derived:                                   # S[k]: x_r[k], r[k-1], ..., r[k-4]
        Sk[0, m0] = 1.0
        Sk[1, m0:m0 + 4] = c
        Sk[2, :nr] = R[0]
        Sk[3, :nr] = c[0] * R[0]
        Sk[3, m0:m0 + 3] = c[1:]
    else:
        Sk[0, m0 + 2] = Sk[1, m0 + 1] = Sk[2, m0] = 1.0
        Sk[3, :nr] = R[0]
    Y = np.zeros((rec.C.shape[0], N))
    Y[:, i0:] = rec.C
    Y += rec.Dd @ Sk
    cov = Y @ Sigma @ Y.T
    # rounding of y Sigma y' for a Sigma correct to a few ulps (after the refinement):
    # u N |y| |Sigma| |y'|, large where an output is a small difference of large states
    u = np.finfo(float).eps / 2
    absSigma = np.abs(Sigma)
    out = {}
    pf = instrument.product_forcing()
    p = len(instrument.channels)
    for i, ch in enumerate(instrument.channels):
        var = float(cov[i, i])
        rounding = 2.0 * u * N * float(np.abs(Y[i]) @ absSigma @ np.abs(Y[i]))
        rounding += _data_rounding(M, Sigma, Y[i], Y[i], u * N)
        out[ch] = {'mean': 0.0, 'variance': var, 'std': math.sqrt(max(var, 0.0)),
                   'rounding': rounding}
    if pf is not None:
        Bf, gch = pf
        rate_row = np.zeros(N)
        if derived:
            rate_row = Sk[3].copy()                 # the sampled theta'[k]: D[k]
        else:
            rate_row[:nr] = R[1]                    # theta'[k]
        e_rate_gd = float(rate_row @ Sigma @ Y[p + 1])
        pr = sam.proper
        dc = -pr.C @ np.linalg.solve(pr.A, Bf)      # DC gain forcing -> channels
        e_rounding = 2.0 * u * N * float(np.abs(rate_row) @ absSigma @ np.abs(Y[p + 1]))
        e_rounding += _data_rounding(M, Sigma, rate_row, Y[p + 1], u * N)
        for i, ch in enumerate(instrument.channels):
            if ch != gch:
                out[ch] = {'mean': float(dc[i] * -e_rate_gd), 'variance': None, 'std': None,
                           'rounding': abs(float(dc[i])) * e_rounding,
                           'reason': 'non-Gaussian (product forcing): only its mean is exact'}
    return out


def sampling_check(roll, instrument, dt, theory_std, tolerance=SAMPLING_TOLERANCE,
                   max_factor=64, reconstruction=None):
    """Whether sampling at ``dt`` resolves each channel: the sampled path against theory.

    An instrument driven by the samples of the roll (the nodes, the replay) sees the roll
    reconstructed between samples; where the instrument responds above the roll's sampled
    band (the gyrotachometer at 119 rad/s, under an angle-form roll whose rate spectrum
    falls only as w^-2), the output of the sampled path has another variance than the
    continuous theory says: at 10 Hz its std is 0.68 of the theory's. The statistics then
    estimate the sampled path, and comparing them with the theory would be wrong; the exact
    variance of the sampled path (:func:`sampled_path_variance`) says by how much.

    Parameters
    ----------
    roll : RollProcess
        Irregular roll.
    instrument : Instrument
    dt : float
        The roll's sample step, s.
    theory_std : dict
        channel -> the continuous theory's std (None where it has none).
    tolerance : float, optional
        Largest ``|sampled std / theory std - 1|`` of a resolved channel.
    max_factor : int, optional
        Rates up to this times ``1 / dt`` (by doublings) are tried for ``needed_hz``.
    reconstruction : str, optional
        Of :func:`sampled_path_variance`: ``'derived'`` where the input gives the angle
        without its rate (the instruments derive it).

    Returns
    -------
    dict
        channel -> ``{'sampled_std', 'ratio', 'resolved', 'needed_hz'}`` for every channel
        with a std in both (the compass deviation has only its mean: left out).
        ``needed_hz``: where the channel is not resolved, the lowest rate ``2^k / dt`` that
        resolves it, None if none up to ``max_factor / dt`` does. A channel whose sampled
        variance is not known to better than the tolerance (its rounding bound) is left out.

    Raises
    ------
    ParameterError
        For harmonic roll, or what :class:`SampledSimulation` refuses.
    """

    def ratios(step):
        out = {}
        for ch, s in sampled_path_variance(roll, instrument, step, reconstruction).items():
            th = theory_std.get(ch)
            if s['variance'] is None or not th:
                continue
            if s['rounding'] > 0.5 * tolerance * s['variance']:
                continue  # rounding, not sampling, would decide it
            out[ch] = (s['std'], s['std'] / th)
        return out

    first = ratios(dt)
    out = {}
    for ch, (std, ratio) in first.items():
        out[ch] = {'sampled_std': std, 'ratio': ratio,
                   'resolved': abs(ratio - 1.0) <= tolerance, 'needed_hz': None}
    pending = {ch for ch, r in out.items() if not r['resolved']}
    factor = 2
    while pending and factor <= max_factor:
        for ch, (_, ratio) in ratios(dt / factor).items():
            if ch in pending and abs(ratio - 1.0) <= tolerance:
                out[ch]['needed_hz'] = factor / dt
                pending.discard(ch)
        factor *= 2
    return out


def _data_rounding(M, Sigma, a, b, rel):
    """First-order bound on ``a Sigma b'`` moved by a rounding ``|dM| <= rel |M|`` of ``M``.

    ``d(a Sigma b') = <V, dM Sigma M' + M Sigma dM'>`` with ``V = M' V M + (a' b + b' a) / 2``
    (the adjoint equation), so ``|d| <= 2 rel sum(|V| o |M| |Sigma| |M'|)``: the condition
    of the Lyapunov equation near ``M = I``, at the cost of one more solve.
    """
    ab = 0.5 * (np.outer(a, b) + np.outer(b, a))
    V = solve_discrete_lyapunov(M.T, ab, method='bilinear')
    absM = np.abs(M)
    return 2.0 * rel * float(np.sum(np.abs(V) * (absM @ np.abs(Sigma) @ absM.T)))


def _refined_discrete_lyapunov(M, Q):
    """``Sigma = M Sigma M' + Q``, refined with its residual computed to ``u^2``.

    ``M`` is near the identity at a fine step (``M = I + A dt + ...``): the bilinear
    solution loses ``1 / (|lambda_min| dt)`` of its digits and its rounding then depends on
    the BLAS kernel, up to 1e-9 relative in a small output of large states (the
    stabilizer's beta at 100 Hz). Up to two corrections ``Sigma += dlyap(M, R)``, with the
    residual ``R`` exact to ``u^2`` (:func:`~gyro_nodes.core.theory.exact_discrete_residual`),
    kept while the residual decreases, as :func:`~gyro_nodes.core.theory.lyapunov` does for
    the continuous equation.
    """
    Sigma = solve_discrete_lyapunov(M, Q, method='bilinear')
    Sigma = 0.5 * (Sigma + Sigma.T)
    R = exact_discrete_residual(M, Sigma, Q)
    for _ in range(2):
        D = solve_discrete_lyapunov(M, 0.5 * (R + R.T), method='bilinear')
        S_next = Sigma + 0.5 * (D + D.T)
        R_next = exact_discrete_residual(M, S_next, Q)
        if not np.linalg.norm(R_next, 1) < np.linalg.norm(R, 1):
            break
        Sigma, R = S_next, R_next
    return Sigma
