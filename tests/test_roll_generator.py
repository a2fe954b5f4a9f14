"""The exact roll generator (MODELS.md 1.4): correlations at every lag, whatever the step.

Every random check is a fixed-seed Monte Carlo held to 4.5 standard deviations of its
estimator, the deviation being derived from the number of independent samples (Bartlett's
formula for autocovariances, ``2 sigma^4 / n`` for variances): with the seed fixed a check
passes or fails for good, and 4.5 sigma (two-sided p = 7e-6) keeps a correct generator
from failing by bad luck while a wrong correlation, a discretization error or a start from
rest is many sigma off.
"""

import copy

import numpy as np
import pytest

from gyro_nodes.core.errors import ParameterError
from gyro_nodes.core.roll import RollGenerator, RollProcess

#: Block sizes the splits go around (the compiled pass has no blocks of its own; these
#: are sizes a caller uses: a message, a few hundred, a few thousand samples).
_CHUNK, _PIECE = 256, 4096

Z = 4.5

ROLLS = {
    'angle': RollProcess.from_params(form='angle'),  # Roitenberg: D = 0.03, mu = 0.1, nu = 0.8
    'rate': RollProcess.from_params(form='rate'),  # Rivkin: D_u = 22.1e-4, mu = 0.1, lam = 0.8
}

#: Lags (s) that are whole multiples of every step tested.
LAGS_S = (0.0, 2.0, 4.0, 6.0, 10.0, 20.0)


def _cross_correlation(roll, tau):
    """``E[r(t + tau) r'(t)] = -K'(tau) = D (nu^2 / lam) exp(-mu |tau|) sin(lam tau)``."""
    tau = np.asarray(tau, dtype=float)
    return (
        roll.variance
        * roll.nu**2
        / roll.lam
        * np.exp(-roll.mu * np.abs(tau))
        * np.sin(roll.lam * tau)
    )


def _bartlett_sd(kxx, kyy, kxy, j, dt, n):
    """Standard deviation of ``mean(x[k + j] y[k])`` over ``n`` products (Gaussian, large n).

    Isserlis' theorem gives ``Var = (1/n) sum_i [Kxx(i) Kyy(i) + Kxy(i + j) Kyx(i - j)]``
    over all integer lags ``i`` (Bartlett 1946), with ``Kxy(tau) = E[x(t + tau) y(t)]`` and
    ``Kyx(tau) = Kxy(-tau)``. The correlations decay as ``exp(-mu |tau|)``; the sum is taken
    to ``|tau| = 400 s``, where ``exp(-0.1 * 400)`` is negligible.
    """
    m = int(400.0 / dt) + j
    i = np.arange(-m, m + 1) * dt
    tj = j * dt
    var = np.sum(kxx(i) * kyy(i) + kxy(i + tj) * kxy(-(i - tj))) / n
    return float(np.sqrt(var))


@pytest.mark.parametrize('dt', [0.05, 0.5, 2.0])
@pytest.mark.parametrize('form', ['angle', 'rate'])
def test_correlations_exact_at_any_step(form, dt):
    """Sample auto- and cross-covariances of ``(r, r')`` match MODELS.md 1.1 at every lag.

    The roll is sampled at 0.05 s, 0.5 s and 2 s. At 2 s a step turns the roll's phase by
    ``lam dt = 1.6 rad`` (a quarter period) and covers 20 % of its correlation time ``1/mu``:
    an approximate discretization (Euler, noise held over the step) would be off by tens of
    percent there; the exact one is within the sampling noise at every step.
    """
    roll = ROLLS[form]
    duration_s = 2e5 if dt >= 0.5 else 1e5
    n = int(duration_s / dt)
    _, x = RollGenerator(roll, dt, np.random.default_rng(20260101)).next(n)
    r, rd = x[:, 0], x[:, 1]
    kr, krd = roll.correlation, roll.rate_correlation

    def kc(tau):
        return _cross_correlation(roll, tau)

    for lag in LAGS_S:
        j = int(round(lag / dt))
        m = n - j
        checks = (
            ('K_r', np.mean(r[j:] * r[:m]), kr(lag), _bartlett_sd(kr, kr, kr, j, dt, m)),
            ("K_r'", np.mean(rd[j:] * rd[:m]), krd(lag), _bartlett_sd(krd, krd, krd, j, dt, m)),
            (
                "E[r(t+tau) r'(t)]",
                np.mean(r[j:] * rd[:m]),
                kc(lag),
                _bartlett_sd(kr, krd, kc, j, dt, m),
            ),
        )
        for name, got, want, sd in checks:
            assert abs(got - want) <= Z * sd, (
                f'{form} dt={dt} {name}({lag} s) = {got:.6g}, theory {want:.6g}, '
                f'{(got - want) / sd:+.2f} sigma (sigma = {sd:.3g})'
            )


@pytest.mark.parametrize('dt', [0.5, 2.0])
@pytest.mark.parametrize('form', ['angle', 'rate'])
def test_stationary_from_the_first_sample(form, dt):
    """Across 20000 seeds, ``x[0]``, ``x[1]`` and ``x[10]`` each have covariance ``P``.

    A generator started at rest, or at ``N(0, Qd)``, has a first-sample covariance far
    below ``P``. Tolerances: a sample variance of ``n`` independent normals (known zero mean)
    has standard deviation ``sqrt(2/n) sigma^2``, a sample covariance of independent ones
    ``sigma_1 sigma_2 / sqrt(n)``; the lag-one moment ``E[x[1] x[0]'] = Phi P`` is checked
    the same way, with ``Var = (P11 P00 + (Phi P)^2) / n`` per entry.
    """
    roll = ROLLS[form]
    P = roll.stationary_covariance()
    template = RollGenerator(roll, dt, np.random.default_rng(0))
    n = 20000
    xs = np.empty((n, 11, 2))
    for seed in range(n):
        g = copy.copy(template)  # the generator not yet started: only its rng differs
        g.rng = np.random.default_rng(seed)
        xs[seed] = g.next(11)[1]
    sd = np.sqrt(np.outer(np.diag(P), np.diag(P)) / n)  # covariance of independent normals
    sd[np.diag_indices(2)] = np.sqrt(2.0 / n) * np.diag(P)
    for k in (0, 1, 10):
        S = xs[:, k].T @ xs[:, k] / n
        assert np.all(np.abs(S - P) <= Z * sd), f'{form}: Cov(x[{k}]) = {S}, P = {P}'
    lag1 = template.Phi @ P  # E[x[1] x[0]'] = Phi P
    S = xs[:, 1].T @ xs[:, 0] / n
    sd1 = np.sqrt((np.outer(np.diag(P), np.diag(P)) + lag1**2) / n)
    assert np.all(np.abs(S - lag1) <= Z * sd1), f"{form}: E[x1 x0'] = {S}, Phi P = {lag1}"


def _split_sizes(rng, total):
    """Block sizes summing to ``total``: ones, twos, and sizes around powers of two."""
    c, piece = _CHUNK, _PIECE
    sizes = [1, 1, 2, 1, 3, c - 1, 1, c, 2, c + 1, 1, 2 * c + 3, 7, piece + 1, 1, piece - 1]
    while sum(sizes) < total:
        sizes.append(int(rng.choice([1, 2, 5, 63, c - 2, c + 5, 3 * c])))
    excess = sum(sizes) - total
    sizes[-1] -= excess
    return [s for s in sizes if s > 0]


@pytest.mark.parametrize('form', ['angle', 'rate', 'harmonic'])
def test_one_call_equals_any_split(form):
    """``next(a); next(b)`` gives bitwise the samples of ``next(a + b)``."""
    roll = RollProcess.from_params(form=form)
    total = 2 * _PIECE + 6 * _CHUNK + 1234
    whole_t, whole = RollGenerator(roll, 0.1, np.random.default_rng(7), t0=3.0).next(total)
    for trial in range(3):
        sizes = _split_sizes(np.random.default_rng(trial), total)
        g = RollGenerator(roll, 0.1, np.random.default_rng(7), t0=3.0)
        parts = [g.next(s) for s in sizes]
        assert g.samples_produced == total
        assert np.array_equal(np.concatenate([p[0] for p in parts]), whole_t)
        assert np.array_equal(np.vstack([p[1] for p in parts]), whole), f'split {sizes}'


def test_zero_samples_and_refusals():
    g = RollGenerator(ROLLS['angle'], 0.1, np.random.default_rng(1))
    t, x = g.next(0)
    assert t.shape == (0,) and x.shape == (0, 2)
    with pytest.raises(ValueError, match='n should be >= 0'):
        g.next(-1)
    with pytest.raises(ParameterError, match='dt'):
        RollGenerator(ROLLS['angle'], 0.0, np.random.default_rng(1))
