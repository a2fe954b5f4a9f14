"""The simulations' compiled inner loop, and the normal sampler it draws from.

:class:`CompiledPass` advances the discrete linear system

    x[k] = Phi x[k-1] + B u[k],    y[k] = C x[k] + D u[k]

over a block of samples in one pass of C (``_kernels.c``), with the input ``u[k]`` either

- ``m`` fresh standard normals (the exact path: ``B`` is a square root of the step's noise
  covariance), drawn by a ziggurat from the bit generator of the caller's
  :class:`numpy.random.Generator`; or
- a *window*: the last ``m / q`` samples of ``q`` signals, oldest first (the sampled
  path's interpolation stencil, ``(r[k-1], r'[k-1], r[k], r'[k])`` for Hermite,
  ``(r[k-3], ..., r[k])`` for Lagrange), so that the stencil is never built in memory;

and optionally a :class:`ProductStage`: the compass forcing ``theta'' gamma`` integrated by
parts from each step's outputs (see :mod:`gyro_nodes.core.simulate`), one more input of the
step after it.

Why compiled. Drawing ``n`` normals per sample with numpy takes about 10 ns each on the
machines here, and a Python loop costs microseconds a sample; ``scipy.signal.lfilter`` per
decoupled section of the system (the engine before this one) cost several passes over the
block and an ill-conditioned decoupling where poles are close. The fused loop draws its
normals in about 3 ns and touches each sample once (``benchmarks/bench_simulate.py``).

Determinism. Each output is a fixed sequence of IEEE operations on the state that the
caller carries between calls: one call over ``N`` samples gives bitwise the same numbers
as any split into calls, on any machine (every multiply-add is fused explicitly, in one
instruction where the CPU has FMA and in software where not, and the build keeps the
compiler from fusing any other). The ziggurat's normals are not numpy's
``standard_normal`` numbers: they are another exact sampler of the same distribution, fed
by the same seeded bit stream.

Accuracy. The loop is the plain recursion in the system's own coordinates (no change of
basis); :meth:`CompiledPass.reference` is the same recursion as a numpy loop, for the
tests, which hold the two together to 1e-11 of each output's range.
"""

from dataclasses import dataclass

import numpy as np

from . import _kernels

__all__ = ['CompiledPass', 'ProductStage', 'ProductState', 'standard_normals',
           'ziggurat_tables']

#: Largest dimension the compiled loop accepts (states, outputs; inputs up to this + 4).
MAX_DIM = 32


def _derived_outputs(C, D, keep):
    """``{i: (j, 'state' or 'input', index, coef)}``: outputs ``i`` whose rows of ``(C, D)``
    are those of a later, computed output ``j`` except for one entry, exactly; ``keep``:
    outputs that must be computed."""
    derived = {}
    p = C.shape[0]
    for i in range(p - 1, -1, -1):
        if i in keep:
            continue
        for j in range(i + 1, p):
            if j in derived:
                continue
            dC, dD = C[i] - C[j], D[i] - D[j]
            nC, nD = np.flatnonzero(dC), np.flatnonzero(dD)
            if len(nC) + len(nD) != 1:
                continue
            if len(nC):
                derived[i] = (j, 'state', int(nC[0]), float(dC[nC[0]]))
            else:
                derived[i] = (j, 'input', int(nD[0]), float(dD[nD[0]]))
            break
    return derived


def _pack_rows(support):
    """An order of the rows of a matrix for blocks of four, padded with -1: greedily, each
    block starts with the row with the most non-zero columns left and takes the rows that
    add the fewest columns to it, so that blocks skip whole zero columns."""
    left = list(range(support.shape[0]))
    order = []
    while left:
        first = max(left, key=lambda r: (support[r].sum(), -r))
        left.remove(first)
        block, cols = [first], support[first].copy()
        while len(block) < 4 and left:
            nxt = min(left, key=lambda r: ((support[r] & ~cols).sum(), -support[r].sum(), r))
            left.remove(nxt)
            block.append(nxt)
            cols |= support[nxt]
        order += block + [-1] * (4 - len(block))
    return order


def standard_normals(rng, n):
    """``n`` standard normals from the ziggurat, drawn from ``rng``'s bit generator."""
    out = np.empty(int(n))
    bg = rng.bit_generator
    with bg.lock:
        _kernels.normals(bg.capsule, out)
    return out


def ziggurat_tables():
    """``(r, v, x, f)``: the tail start, the strips' common area, their edges (257) and
    ``exp(-x^2/2)`` at the edges, as the sampler computed them at import."""
    r, v, x, f = _kernels.ziggurat_tables()
    return r, v, np.array(x), np.array(f)


@dataclass(frozen=True)
class ProductStage:
    """The compass's product forcing, an input ``J[k]`` of the system computed each step
    from the outputs it has without it:

        J[k] = (A[k] - A[k-1]) - (B[k] + B[k-1]),
        A = (c_v/2 w + g) w,   B = dt/2 w g'
        x[k] += bJ J[k],    y[k] += C bJ J[k]

    that is ``c_v/2 [w^2] + [w g] - dt/2 (w g' + w g')``, with ``w = theta'`` the output
    ``i_rate`` (or, when ``i_rate < 0``, the window's second signal) and ``g``, ``g'`` the
    outputs ``i_g``, ``i_gd``. The outputs that ``J`` is made of must not depend on ``J``
    (the compass's tilt does not feel the azimuth forcing): the owner of the system checks
    this.

    ``rule='left_point'`` takes ``J[k] = gamma[k-1] (w[k] - w[k-1])`` instead, the Ito
    product, which is wrong for a smooth roll: it exists to show that the tests tell the
    two apart.
    """

    bJ: np.ndarray
    c_v: float
    dt: float
    i_rate: int
    i_g: int
    i_gd: int
    rule: str = 'by_parts'


class ProductState:
    """What the product stage carries between calls: ``A`` and ``B`` of the last sample and
    its ``J``, which the pass's state ``x`` does not include yet (the system's state is
    ``x + bJ J``: :meth:`CompiledPass.state`)."""

    def __init__(self):
        self.prev = np.zeros(3)

    def first(self, stage, w, g, gd):
        """Make ``(w, g, g')`` the last sample seen, with no ``J`` pending."""
        if stage.rule == 'left_point':
            self.prev[:] = (w, g, 0.0)
            return
        A = (0.5 * stage.c_v * w + g) * w
        B = 0.5 * stage.dt * w * gd
        self.prev[:] = (A, B, 0.0)


class CompiledPass:
    """``x[k] = Phi x[k-1] + B u[k]``, ``y[k] = C x[k] + D u[k]`` in one compiled loop.

    The loop evaluates the stacked step ``(x[k], y[k]) = S (u[k], x[k-1])`` with
    ``S = [[B, Phi], [C B + D, C Phi]]``, one product per sample, its rows in blocks of
    four that skip the columns that are zero on them.

    Parameters
    ----------
    Phi : (n, n); B : (n, m); C : (p, n); D : (p, m), optional
    window : int, optional
        Signals per sample of a window input (``m`` must be a multiple); ``None`` for a
        noise input (or no input, ``m = 0``).
    product : ProductStage, optional
    """

    def __init__(self, Phi, B, C, D=None, window=None, product=None):
        self.Phi = np.array(Phi, dtype=float, ndmin=2)
        n = self.Phi.shape[0]
        if self.Phi.shape != (n, n):
            raise ValueError(f'Phi should be square, got {self.Phi.shape}')
        self.Bin = np.array(B, dtype=float).reshape(n, -1)
        m = self.Bin.shape[1]
        self.C = np.array(C, dtype=float).reshape(-1, n)
        p = self.C.shape[0]
        self.Dd = np.zeros((p, m)) if D is None else np.array(D, dtype=float).reshape(p, m)
        if n > MAX_DIM or p > MAX_DIM or m > MAX_DIM + 4:
            raise ValueError(f'the compiled pass takes at most {MAX_DIM} states and '
                             f'outputs, got n={n}, m={m}, p={p}')
        if window is not None and (window not in (1, 2) or m % window):
            raise ValueError(f'a window input needs 1 or 2 signals dividing m={m}')
        self.window = window
        self.n, self.m, self.p = n, m, p
        # an output that differs from a later one by a multiple of one state or one input
        # (the compass's gamma = g + c_v theta') is that output plus the multiple
        derived = _derived_outputs(self.C, self.Dd, () if product is None else
                                   (product.i_rate, product.i_g, product.i_gd))
        computed = [i for i in range(p) if i not in derived]
        C, D = self.C[computed], self.Dd[computed]
        S = np.block([[self.Bin, self.Phi], [C @ self.Bin + D, C @ self.Phi]])
        self.product = product
        if product is not None:
            # J[k] enters the step after it as one more input: x[k] = z[k] + bJ J[k] is
            # never formed, the next step adds S_x bJ J[k] to S_x z[k]
            bJ = np.array(product.bJ, dtype=float).reshape(n)
            self._bJ = bJ
            S = np.hstack([S[:, :m], S[:, m:] @ bJ[:, None], S[:, m:]])
        mi = S.shape[1] - n                     # inputs of the step, J included
        R = S.shape[0]
        # rows that are equal (an output that is a state, as the roll's in the exact path)
        # are computed once
        first = {}
        rep = np.array([first.setdefault((S[r] + 0.0).tobytes(), r) for r in range(R)])
        unique = np.flatnonzero(rep == np.arange(R))
        order = [unique[i] if i >= 0 else -1 for i in _pack_rows(S[unique] != 0)]
        nb = len(order) // 4
        pos = np.empty(R, dtype=np.intc)
        for i, r in enumerate(order):
            if r >= 0:
                pos[r] = i
        pos = pos[rep]
        self._xrow = np.ascontiguousarray(pos[:n])
        yrow = np.empty(p, dtype=np.intc)
        yext = np.full(p, -1, dtype=np.intc)
        ycoef = np.zeros(p)
        yrow[computed] = pos[n:]
        for i, (j, kind, idx, coef) in derived.items():
            yrow[i] = yrow[j]
            yext[i] = self._xrow[idx] if kind == 'state' else 4 * nb + idx
            ycoef[i] = coef
        self._yrow, self._yext, self._ycoef = yrow, yext, ycoef
        nu, nx, col, val = [], [], [], []
        for b in range(nb):
            rows = order[4 * b:4 * b + 4]
            block = np.zeros((4, mi + n))
            for i, r in enumerate(rows):
                if r >= 0:
                    block[i] = S[r]
            used = np.flatnonzero(np.any(block != 0, axis=0))
            nu.append(int(np.sum(used < mi)))
            nx.append(int(np.sum(used >= mi)))
            # inputs by their index in u, states by where their row is in the last step
            col.extend(int(j) if j < mi else int(pos[j - mi]) for j in used)
            val.extend(block[:, j] for j in used)
        self._nu = np.array(nu, dtype=np.intc)
        self._nx = np.array(nx, dtype=np.intc)
        self._col = np.array(col, dtype=np.intc)
        self._val = np.ascontiguousarray(np.reshape(val, (-1, 4)), dtype=float)
        # up to four blocks, the dense columns (inputs, then states in their order)
        self._dense = None
        if nb <= 4:
            dense = np.zeros((mi + n, 4 * nb))
            for i, r in enumerate(order):
                if r >= 0:
                    dense[:, i] = S[r]
            self._dense = np.ascontiguousarray(dense)
            nz = np.any(dense.reshape(mi + n, nb, 4) != 0, axis=2)
            self._mask = np.ascontiguousarray(nz @ (1 << np.arange(nb)), dtype=np.intc)
        else:
            self._mask = None
        self._blocks = (self._nu, self._nx, self._col, self._val, self._dense, self._mask,
                        self._xrow, self._yrow, self._yext, self._ycoef)
        self._prod = None
        if product is not None:
            if product.rule not in ('by_parts', 'left_point'):
                raise ValueError(f"rule should be 'by_parts' or 'left_point', got "
                                 f'{product.rule!r}')
            self._prod = (np.ascontiguousarray(self.C @ bJ), float(product.c_v),
                          float(product.dt), int(product.i_rate), int(product.i_g),
                          int(product.i_gd), product.rule == 'left_point')

    @property
    def order(self):
        return self.n

    def state(self, x, prod_state=None):
        """The system's state for the pass's carried ``x`` (they differ by the last ``J``
        of a product stage, which the pass adds in its next step)."""
        if self.product is None:
            return np.array(x, dtype=float)
        return x + self._bJ * prod_state.prev[2]

    def _outs(self, outs, N):
        checked = []
        for arr, first, cols in outs:
            if not (isinstance(arr, np.ndarray) and arr.dtype == np.float64
                    and arr.flags.c_contiguous and arr.shape == (N, cols)):
                raise ValueError(f'an output should be a C-contiguous float64 ({N}, {cols})')
            checked.append((arr, int(first), int(cols)))
        return tuple(checked)

    def _prod_args(self, state):
        if self._prod is None:
            if state is not None:
                raise ValueError('this pass has no product stage, but got its state')
            return None
        if state is None:
            raise ValueError('this pass has a product stage: give its state')
        self._state(state.prev, 3, 'the product state')
        return (self._prod[0], state.prev, *self._prod[1:])

    @staticmethod
    def _state(x, size, what):
        if not (isinstance(x, np.ndarray) and x.dtype == np.float64
                and x.flags.c_contiguous and x.flags.writeable and x.size == size):
            raise ValueError(f'{what} should be a writable float64 array of {size}')

    def run_noise(self, rng, x, N, outs, prod_state=None):
        """Advance ``x`` (updated in place) by ``N`` samples of normal input from ``rng``;
        ``outs``: ``(array (N, cols), first output, cols)`` to fill."""
        if self.window is not None:
            raise ValueError('this pass has a window input')
        self._state(x, self.n, 'x')
        N = int(N)
        prod = self._prod_args(prod_state)
        outs = self._outs(outs, N)
        bg = rng.bit_generator
        with bg.lock:
            _kernels.run(self.n, self.m, self.p, *self._blocks, x, N, bg.capsule, None, 0, (),
                         outs, prod)

    def run_window(self, x, win, sigs, outs, prod_state=None, N=None):
        """Advance ``x`` and the window ``win`` (both updated in place) through the samples
        of the signals ``sigs`` (one or two arrays of ``N``; none, with ``N``, for a system
        without input)."""
        if self.window is None and self.m:
            raise ValueError('this pass has a noise input')
        self._state(x, self.n, 'x')
        self._state(win, self.m, 'win')
        # any stride of whole doubles will do (the columns of a roll block are read in
        # place); an unaligned view (a column of decoded CDR rows) is copied first
        sigs = tuple(np.asarray(s, dtype=float).reshape(-1) for s in sigs)
        sigs = tuple(s if s.flags.aligned else s.copy() for s in sigs)
        q = self.window or 0
        if len(sigs) != q or len({s.size for s in sigs}) > 1:
            raise ValueError(f'give {q} signals of one length')
        N = sigs[0].size if sigs else int(N)
        prod = self._prod_args(prod_state)
        outs = self._outs(outs, N)
        _kernels.run(self.n, self.m, self.p, *self._blocks, x, N, None, win, q, sigs, outs,
                     prod)

    def reference(self, u, x, prod_state=None, rates=None):
        """The recursion as a plain numpy loop over explicit inputs ``u`` (N, m), in the
        form ``x = Phi x + B u``, ``y = C x + D u`` (not the stacked one).

        Returns ``(y (N, p), x_last)``; ``rates`` stands in for the window's second signal
        when the product stage takes its rate from there.
        """
        u = np.asarray(u, dtype=float)
        u = u.reshape(u.shape[0], self.m)
        x = np.array(x, dtype=float)
        y = np.empty((u.shape[0], self.p))
        pr = self.product
        if pr is not None:
            bJ = np.ravel(pr.bJ)
            Ap, Bp, _ = prod_state.prev
            x = self.state(x, prod_state)
        for k in range(u.shape[0]):
            x = self.Phi @ x + self.Bin @ u[k]
            y[k] = self.C @ x + self.Dd @ u[k]
            if pr is not None:
                w = y[k, pr.i_rate] if pr.i_rate >= 0 else rates[k]
                if pr.rule == 'left_point':
                    J = (pr.c_v * Ap + Bp) * (w - Ap)
                    Ap, Bp = w, y[k, pr.i_g]
                else:
                    A = (0.5 * pr.c_v * w + y[k, pr.i_g]) * w
                    B = 0.5 * pr.dt * w * y[k, pr.i_gd]
                    J = (A - Ap) - (B + Bp)
                    Ap, Bp = A, B
                x = x + bJ * J
                y[k] += self.C @ bJ * J
        return y, x
