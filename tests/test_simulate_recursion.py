"""LinearRecursion (the roll generator's loop) equals the plain loop on the simulations'
systems, and does not depend on block cuts."""

import numpy as np
import pytest
from scipy.linalg import block_diag, expm

from gyro_nodes.core import recursion
from gyro_nodes.core.instruments import make_instrument
from gyro_nodes.core.recursion import LinearRecursion, propagate
from gyro_nodes.core.roll import RollGenerator
from gyro_nodes.core.simulate import ExactSimulation, SampledSimulation
from gyro_nodes.core.theory import default_roll_for
from sim_cases import simulation_cases

#: Agreement with the plain loop, relative to each output channel's largest value over a
#: few thousand samples. The sections' rounding is of order eps times the conditioning of
#: the block-diagonalization (bounded by its thresholds) times the number of steps; the
#: worst case seen over all the systems below is 3.6e-12.
RTOL = 1e-11


def _stencil(reconstruction, r, rd):
    """The sampled path's stencil inputs (N - 1, 4) for the samples after the first."""
    if reconstruction == 'hermite':
        return np.column_stack([r[:-1], rd[:-1], r[1:], rd[1:]])
    full = np.concatenate([[r[0]] * 3, r[1:]])
    return np.column_stack([full[:-3], full[1:-2], full[2:-1], full[3:]])


def _recorded_runs():
    """(label, recursion, u, x0): the simulations' own systems, as LinearRecursion (which the
    roll generator runs on), with inputs of their kind: the exact path's normals from its
    stationary state, the sampled path's stencil of a real roll."""
    out = []
    for label, inst, roll in simulation_cases():
        base = 'rate' if roll.form == 'rate' else 'angle'
        for dt in (0.01, 0.1, 1.0):
            rng = np.random.default_rng(1)
            ex = ExactSimulation(roll, inst, dt, rng)
            k = ex.rec
            rec = LinearRecursion(k.Phi, k.Bin if k.m else np.zeros((k.n, 1)), k.C)
            x0 = (ex._L0 @ rng.standard_normal(k.n) if roll.is_random
                  else np.array(ex._x0, dtype=float))
            u = rng.standard_normal((3000, rec.Bin.shape[1])) if k.m else np.zeros((3000, 1))
            out.append((f'{label} exact dt={dt}', rec, u, x0))
            sa = SampledSimulation(inst, dt, base=base, roll=roll)
            k = sa.rec
            rec = LinearRecursion(k.Phi, k.Bin, k.C, k.Dd)
            _, x = RollGenerator(roll, dt, np.random.default_rng(2)).next(3001)
            rd = x[:, 1] if base == 'angle' else np.zeros(len(x))
            u = _stencil(sa.reconstruction, x[:, 0], rd)
            x0 = sa._init_map @ np.array([x[0, 0], rd[0]])
            out.append((f'{label} sampled dt={dt}', rec, u, x0))
    return out


RUNS = _recorded_runs()


@pytest.mark.parametrize('label, rec, u, x0', RUNS, ids=[r[0] for r in RUNS])
def test_sections_equal_the_plain_loop(label, rec, u, x0):
    """Outputs, states and final state equal ``_direct`` on the simulations' own inputs."""
    y, x_last, X = rec.run(u, x0, return_states=True)
    yd, xd, Xd = rec._direct(u, x0, True)
    scale = np.max(np.abs(yd), axis=0)
    scale[scale == 0] = 1.0
    err = np.max(np.abs(y - yd), axis=0) / scale
    assert np.all(err <= RTOL), f'{label} ({rec.method}): relative errors {err}'
    # states: relative to each component's size, floored at 1e-3 of the largest one (a
    # state that stays near zero, such as the compass's damper tilt, is held absolutely)
    xscale = np.max(np.abs(Xd), axis=0)
    xscale = np.maximum(xscale, 1e-3 * xscale.max())
    assert np.all(np.abs(x_last - xd) <= 1e-9 * xscale), label
    assert np.all(np.max(np.abs(X - Xd), axis=0) <= 1e-9 * xscale), label


def _jordan_and_friends():
    rng = np.random.default_rng(3)
    rot = np.array([[0.99, -0.05], [0.05, 0.99]])
    yield 'jordan 3', np.array([[0.9, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]])
    yield 'repeated pair', np.block([[rot, 0.3 * np.eye(2)], [np.zeros((2, 2)), rot]])
    yield 'repeated real', block_diag(0.7, 0.7, 0.2)
    yield 'random stable', expm(0.1 * (rng.standard_normal((6, 6)) - 3.0 * np.eye(6)))
    yield 'rotation', np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])


@pytest.mark.parametrize('label, Phi', list(_jordan_and_friends()))
def test_defective_and_clustered_matrices(label, Phi):
    rng = np.random.default_rng(4)
    n = Phi.shape[0]
    rec = LinearRecursion(
        Phi, rng.standard_normal((n, 2)), rng.standard_normal((3, n)), rng.standard_normal((3, 2))
    )
    u = rng.standard_normal((2000, 2))
    x0 = rng.standard_normal(n)
    y, x_last = rec.run(u, x0)
    yd, xd = rec._direct(u, x0, False)
    assert np.max(np.abs(y - yd)) <= RTOL * np.max(np.abs(yd)), (label, rec.method)
    assert np.max(np.abs(x_last - xd)) <= RTOL * np.max(np.abs(yd)), label


def _cuts(rng, total):
    """Cuts: single samples, sizes around the BLAS chunk and around the piece length."""
    c, piece = recursion._CHUNK, recursion._PIECE
    sizes = [1, 1, 2, 3, 1, c - 1, 1, c, 1, c + 1, 2, piece + 1, 1, piece - 1]
    while sum(sizes) < total:
        sizes.append(int(rng.choice([1, 2, 17, c - 3, c + 3, 2 * c])))
    sizes[-1] -= sum(sizes) - total
    return np.cumsum([0] + [s for s in sizes if s > 0])


@pytest.mark.parametrize('label, rec, u, x0', RUNS[::5], ids=[r[0] for r in RUNS[::5]])
def test_one_call_equals_any_split(label, rec, u, x0):
    """Any cut of the input into blocks, down to single samples, changes no bit.

    The whole input is longer than two pieces, so the one call goes by pieces too.
    """
    u = np.concatenate([u] * ((2 * recursion._PIECE + 5 * recursion._CHUNK) // len(u) + 1))
    y, x_last = rec.run(u, x0)
    for trial in range(2):
        cuts = _cuts(np.random.default_rng(trial), len(u))
        x = x0
        parts = []
        for a, b in zip(cuts[:-1], cuts[1:]):
            yb, x = rec.run(u[a:b], x)
            parts.append(yb)
        assert np.array_equal(np.vstack(parts), y), f'{label}: split {np.diff(cuts)}'
        assert np.array_equal(x, x_last), label


def test_interleaved_streams_and_foreign_states():
    """Two streams through one recursion stay bitwise their own; a foreign ``x0`` is exact."""
    inst = make_instrument('gyrocompass')
    ex = ExactSimulation(default_roll_for(inst), inst, 0.05, np.random.default_rng(5))
    rec = LinearRecursion(ex.rec.Phi, ex.rec.Bin, ex.rec.C)
    rng = np.random.default_rng(6)
    u1, u2 = rng.standard_normal((2, 700, rec.Bin.shape[1]))
    x1 = x2 = ex._L0 @ rng.standard_normal(rec.order)
    ref1 = rec.run(u1, x1)[0]
    ref2 = rec.run(u2, x2)[0]
    got1, got2 = [], []
    for a in range(0, 700, 100):
        y, x1 = rec.run(u1[a : a + 100], x1)
        got1.append(y)
        y, x2 = rec.run(u2[a : a + 100], x2)
        got2.append(y)
    assert np.array_equal(np.vstack(got1), ref1)
    assert np.array_equal(np.vstack(got2), ref2)
    # a state the recursion never returned is mapped into its coordinates
    x_foreign = ex._L0 @ rng.standard_normal(rec.order)
    y = rec.run(u1, x_foreign)[0]
    yd = rec._direct(u1, x_foreign, False)[0]
    assert np.all(np.max(np.abs(y - yd), axis=0) <= RTOL * np.max(np.abs(yd), axis=0))


def test_shapes_and_refusals():
    Phi = np.diag([0.5, 0.25])
    rec = LinearRecursion(Phi, np.ones((2, 1)))
    y, x = rec.run(np.zeros((0, 1)), [1.0, 2.0])
    assert y.shape == (0, 2) and np.array_equal(x, [1.0, 2.0])
    y, x, X = rec.run(np.zeros(0), [1.0, 2.0], return_states=True)
    assert X.shape == (0, 2)
    y, x = rec.run(np.ones(3), [0.0, 0.0])  # a 1-D input is one column
    assert y.shape == (3, 2)
    assert np.allclose(y[:, 0], [1.0, 1.5, 1.75]) and np.allclose(x, [1.75, 1.3125])
    with pytest.raises(ValueError, match=r'u should be \(N, 1\), got \(3, 2\)'):
        rec.run(np.ones((3, 2)), [0.0, 0.0])
    with pytest.raises(ValueError, match='Phi should be'):
        LinearRecursion(np.ones((2, 3)), np.ones(2))
    static = LinearRecursion(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), [[2.0, 3.0]])
    y, x = static.run(np.ones((4, 2)), np.zeros(0))
    assert np.array_equal(y, np.full((4, 1), 5.0)) and x.shape == (0,)


def test_propagate():
    Phi = np.array([[0.9, 0.1], [-0.1, 0.9]])
    v = np.random.default_rng(8).standard_normal((50, 2))
    X = propagate(Phi, v, [1.0, 0.0])
    x = np.array([1.0, 0.0])
    for k in range(50):
        x = Phi @ x + v[k]
        assert np.allclose(X[k], x, rtol=0, atol=1e-13)
