"""Fast evaluation of the discrete linear recursion used by every simulation.

    x[k] = Phi x[k-1] + Bin u[k],   y[k] = C x[k] + Dd u[k]

A Python loop over ``k`` costs microseconds per sample. Here a block is evaluated in
decoupled coordinates of ``Phi``, one first-order recursion per *section*, each run in C
by ``scipy.signal.lfilter``; the maps from the inputs to the sections and from the sections
to the outputs are matrix products (BLAS), so that a block of ``N`` samples costs one pass
of ``lfilter`` per section plus two products.

Decomposition. ``Phi`` is brought to block-diagonal real Schur form (Bavely and Stewart:
real Schur form, then Sylvester equations split off clusters of eigenvalues whenever the
transformation stays well conditioned, ``max |X| <= _X_MAX``). A cluster of one real
eigenvalue is a real section; one complex pair is one complex section whose doubled real
part is the pair's contribution (the conjugate is never filtered). Eigenvalues that cannot
be split well (repeated or close poles: a critically damped instrument, the compass's
near-critically damped slow modes) stay in one cluster, whose sections are coupled
through the triangular part (section ``j`` is driven by ``s_l[k-1]``, ``l > j``). The
decomposition is done on the states divided by their typical sizes (the controllability
Gramian), so that its rounding is relative to each component's own size; the poles of the
isolated sections are taken from the diagonal blocks of the block-triangular form of
``Phi`` (the cascade roll -> instrument), where they are well conditioned. States that no
input reaches (a group of ``Phi`` apart from the others, with zero rows of ``Bin``: the
compass's gyrosphere under its product forcing) get a recursion of their own, run only
while they are not zero. The sections agree with the plain loop
:meth:`LinearRecursion._direct` to about 1e-12 relative over thousands of samples (the
tests hold them to it).

Determinism. The outputs of a sample do not depend on how the input is cut into blocks:
one call over ``N`` samples gives bitwise the same numbers as any sequence of calls over
its pieces, each starting from the ``x_last`` the previous one returned. For that

- every block runs through the same sections, whatever its length (there is no separate
  loop for short blocks);
- every product handed to BLAS has one fixed shape, ``(r, k) @ (k, _CHUNK)``, the last
  chunk zero-padded: BLAS chooses its kernel (``gemv`` for a single column, small-matrix
  or tiled ``gemm``, threads) from the shape, so a one-sample block would otherwise be
  rounded differently from the same sample inside a long block;
- the coupling of sections is done in real elementwise arithmetic (numpy's complex
  product may fuse a multiply and an add in its vector loop but not in its scalar tail);
- the recursion remembers the exact internal state (``lfilter``'s final conditions) of
  the last few ``x_last`` it returned, and continues from it when one of them is handed
  back as ``x0``; any other ``x0`` is mapped into the sections' coordinates.
"""

import warnings
from collections import OrderedDict

import numpy as np
from scipy.linalg import schur, solve_discrete_lyapunov
from scipy.linalg.lapack import dtrexc, dtrsyl
from scipy.signal import lfilter

try:    # what lfilter calls for a recursive filter, without its ~13 us of argument checks
    from scipy.signal._sigtools import _linear_filter
except ImportError:                                 # pragma: no cover
    _linear_filter = None

__all__ = ['LinearRecursion', 'propagate']

#: Largest entry of a Sylvester solution that splits two clusters of eigenvalues.
_X_MAX = 3.0
#: Largest condition number of the eigenvectors of a 2x2 block taken as one section.
_COND_MAX = 1000.0
#: Number of returned states whose exact internal state is remembered.
_CACHE_SIZE = 8
#: Columns of every product handed to BLAS (see :func:`_times_columns`).
_CHUNK = 2048
#: Longest block evaluated at once; a longer input goes by pieces of this length.
_PIECE = 16 * _CHUNK


_B = np.array([1.0])


def _recurse(a, x, zi):
    """``lfilter([1], a, x, zi=zi)``: the same C routine, called directly when available."""
    if _linear_filter is not None:
        return _linear_filter(_B, a, x, -1, zi)
    return lfilter(_B, a, x, zi=zi)


class _Section:
    """One first-order recursion ``s[k] = pole s[k-1] + w[k] (+ coupling)``."""

    __slots__ = ('pole', 'complex', 'rows', 'coupling', 'a')

    def __init__(self, pole, is_complex, rows, coupling=()):
        self.complex = is_complex
        self.rows = rows                    # rows of the real state vector it fills
        self.coupling = list(coupling)      # (section index, real matrix) of s[l][k-1]
        self.set_pole(pole)

    def set_pole(self, pole):
        self.pole = complex(pole) if self.complex else float(np.real(pole))
        self.a = np.array([1.0, -self.pole])


def _schur_blocks(T, start=0, stop=None):
    """``(first row, size)`` of the diagonal blocks of a real Schur form."""
    stop = T.shape[0] if stop is None else stop
    out, i = [], start
    while i < stop:
        k = 2 if i + 1 < stop and T[i + 1, i] != 0.0 else 1
        out.append((i, k))
        i += k
    return out


def _block_eigs(T, i, k):
    return np.linalg.eigvals(T[i:i + k, i:i + k])


def _decouple(Phi):
    """Block-diagonal real Schur form ``Phi = V diag(T_c) V^-1`` (Bavely and Stewart).

    Starting from the real Schur form, each leading cluster of diagonal blocks is split
    off the trailing part by the Sylvester equation ``T11 X - X T22 = -T12`` when
    ``max |X| <= _X_MAX``; otherwise the trailing block with the nearest eigenvalue is
    moved next to the cluster (``dtrexc``) and joins it. Returns ``T`` (block diagonal),
    ``V`` and the clusters as ``(first row, size)``.
    """
    T, V = schur(Phi, output='real')
    n = T.shape[0]
    clusters = []
    pos = 0
    while pos < n:
        k = _schur_blocks(T, pos)[0][1]
        while pos + k < n:
            A11, A22 = T[pos:pos + k, pos:pos + k], T[pos + k:, pos + k:]
            X, scale, info = dtrsyl(A11, A22, -T[pos:pos + k, pos + k:], isgn=-1)
            if info == 0 and scale > 0 and np.max(np.abs(X)) <= _X_MAX * scale:
                X = X / scale
                V[:, pos + k:] += V[:, pos:pos + k] @ X
                T[pos:pos + k, pos + k:] = 0.0
                break
            ev = _block_eigs(T, pos, k)
            trailing = _schur_blocks(T, pos + k)
            dist = [np.min(np.abs(ev[:, None] - _block_eigs(T, i, kb)[None, :]))
                    for i, kb in trailing]
            i = trailing[int(np.argmin(dist))][0]
            if i > pos + k:
                T2, V2, info = dtrexc(T, V, i + 1, pos + k + 1)
                if info == 0:               # else the swap is ill-conditioned: take the
                    T, V = T2, V2           # neighbour instead
            k += _schur_blocks(T, pos + k)[0][1]
        clusters.append((pos, k))
        pos += k
    return T, V, clusters


def _block_sections(B):
    """Sections of one diagonal block ``B`` (1x1 or 2x2) of the Schur form.

    Returns a list of ``(pole, is_complex, internal coupling)`` with ``left`` (rows x size)
    and ``basis`` (size x rows): the block's state ``s = basis @ rows``, ``rows = left @ s``.
    """
    if B.shape[0] == 1:
        return [(B[0, 0], False, [])], np.eye(1), np.eye(1)
    lam, W = np.linalg.eig(B)
    j = int(np.argmax(lam.imag))
    if np.linalg.cond(W) <= _COND_MAX:
        w = W[:, j]
        wl = np.linalg.inv(W)[j]
        left = np.array([wl.real, wl.imag])
        basis = np.column_stack([2.0 * w.real, -2.0 * w.imag])
        return [(lam[j], True, [])], left, basis
    # nearly defective: the complex Schur form, two sections coupled
    R, U = schur(B.astype(complex), output='complex')
    Uh = U.conj().T
    left = np.array([Uh[0].real, Uh[0].imag, Uh[1].real, Uh[1].imag])
    basis = np.column_stack([U[:, 0].real, -U[:, 0].imag, U[:, 1].real, -U[:, 1].imag])
    c = R[0, 1]
    K = np.array([[c.real, -c.imag], [c.imag, c.real]])
    return [(R[0, 0], True, [(1, K)]), (R[1, 1], True, [])], left, basis


def _state_scale(Phi, Bin):
    """Typical size of each state component: ``sqrt(diag W)``, ``W = Phi W Phi' + B B'``.

    ``B = Bin`` (``B = I`` when ``Bin`` is zero) and ``Phi`` is shrunk inside the unit
    circle when it is not stable. The decomposition is done on the states divided by these
    sizes, so that its rounding is relative to each component's own size (an instrument's
    small error state next to the large roll states) rather than to the largest.
    """
    n = Phi.shape[0]
    B = Bin if np.any(Bin) else np.eye(n)
    rho = np.max(np.abs(np.linalg.eigvals(Phi)))
    P = Phi if rho < 1.0 - 1e-9 else Phi / (rho * (1.0 + 1e-3))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')     # a heuristic: an ill-conditioned solve will do
            W = solve_discrete_lyapunov(P, B @ B.T, method='bilinear')
    except (ValueError, np.linalg.LinAlgError):
        return np.ones(n)
    d = np.diag(W)
    if not (np.all(np.isfinite(d)) and d.max() > 0):
        return np.ones(n)
    return np.sqrt(np.maximum(d, 1e-24 * d.max()))


def _groups(Phi):
    """Sets of states that do not interact (connected components of ``Phi``'s nonzeros)."""
    n = Phi.shape[0]
    link = (Phi != 0.0) | (Phi.T != 0.0) | np.eye(n, dtype=bool)
    label = np.arange(n)
    for _ in range(n):                      # propagate the smallest label
        new = np.array([label[link[i]].min() for i in range(n)])
        if np.array_equal(new, label):
            break
        label = new
    return [np.flatnonzero(label == c) for c in np.unique(label)]


def _accurate_eigenvalues(Phi):
    """Eigenvalues of ``Phi`` from the diagonal blocks of its block-triangular form.

    A cascade (the roll driving an instrument) makes ``Phi`` block triangular up to a
    permutation; the eigenvalues of the whole matrix can then be ill-conditioned (an
    eigen-solver's error of order ``eps kappa``) where those of each diagonal block are not.
    The blocks are the strongly connected components of the graph of the nonzero entries.
    """
    n = Phi.shape[0]
    reach = (Phi != 0.0) | np.eye(n, dtype=bool)
    for _ in range(max(1, int(np.ceil(np.log2(max(n, 2)))))):     # transitive closure
        reach = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
    same = reach & reach.T                  # i, j reach each other: one diagonal block
    out, done = [], np.zeros(n, dtype=bool)
    for i in range(n):
        if not done[i]:
            idx = np.flatnonzero(same[i])
            done[idx] = True
            out.append(np.linalg.eigvals(Phi[np.ix_(idx, idx)]))
    return np.concatenate(out)


def _plan(Phi, scale):
    """Sections, the map ``left`` from the state to the rows and ``basis`` back."""
    Phi = np.array(Phi, dtype=float)
    T, V, clusters = _decouple(Phi * scale[None, :] / scale[:, None])
    sections, blocks = [], []       # blocks: (first row in T, size, left, basis, sections)
    isolated = []                   # sections that are a cluster by themselves
    row = 0
    for pos, k in clusters:
        members = []
        for i, kb in _schur_blocks(T, pos, pos + k):
            secs, left, basis = _block_sections(T[i:i + kb, i:i + kb])
            idx = []
            first_row = row
            for pole, cplx, internal in secs:
                size = 2 if cplx else 1
                sec = _Section(pole, cplx, tuple(range(row, row + size)))
                sec.coupling = [(len(sections) + d, K) for d, K in internal]
                idx.append(len(sections))
                sections.append(sec)
                row += size
            members.append((i, kb, left, basis, idx, first_row))
        # the cluster's coupling T[b, l] s_l, l after b, in the rows' coordinates
        for bi, (i, kb, left_b, _, idx_b, row_b) in enumerate(members):
            for li, kl, _, basis_l, idx_l, row_l in members[bi + 1:]:
                Tbl = T[i:i + kb, li:li + kl]
                if not np.any(Tbl):
                    continue
                K = left_b @ Tbl @ basis_l
                for sj in idx_b:
                    rj = [r - row_b for r in sections[sj].rows]
                    for sl in idx_l:
                        rl = [r - row_l for r in sections[sl].rows]
                        sections[sj].coupling.append((sl, K[np.ix_(rj, rl)]))
        blocks += members
        if len(members) == 1 and len(members[0][4]) == 1:
            isolated.append(members[0][4][0])
    # The Schur form of the scaled matrix has eigenvalue errors of order eps |Phi_scaled|
    # kappa, which a long run turns into a drift of phase and decay; an isolated section
    # takes the eigenvalue of its diagonal block instead.
    lam = _accurate_eigenvalues(Phi)
    for j in isolated:
        sec = sections[j]
        best = lam[np.argmin(np.abs(lam - sec.pole))]
        if abs(best - sec.pole) <= 1e-8 * max(abs(sec.pole), 1e-300):
            sec.set_pole(best)
    n = Phi.shape[0]
    Vinv = np.linalg.inv(V) / scale[None, :]
    V = V * scale[:, None]
    left = np.zeros((row, n))
    basis = np.zeros((n, row))
    for i, kb, lb, bb, _, r in blocks:
        left[r:r + lb.shape[0]] = lb @ Vinv[i:i + kb]
        basis[:, r:r + lb.shape[0]] = V[:, i:i + kb] @ bb
    return sections, left, basis


def _padded(N):
    """``N`` rounded up to a whole number of chunks."""
    return -(-N // _CHUNK) * _CHUNK


def _times_columns(A, u):
    """``A @ u.T`` (r, N) for ``u`` (N, m) C-contiguous, in chunks of one fixed shape.

    Every product handed to BLAS is ``(r, m) @ (m, _CHUNK)`` with the same memory layout
    (the last chunk is zero-padded), so a sample's rounding does not depend on where the
    block it belongs to starts or ends: BLAS picks its kernel (gemv, small-matrix or tiled
    gemm, threads) from the shape, and within one kernel every full tile is computed alike.
    Returns an array of ``_padded(N)`` columns.
    """
    N, m = u.shape
    L = _CHUNK
    Np = _padded(N)
    c = N // L
    out = np.empty((A.shape[0], Np))
    view = out.reshape(A.shape[0], Np // L, L).transpose(1, 0, 2)
    if c:
        np.matmul(A, u[:c * L].reshape(c, L, m).transpose(0, 2, 1), out=view[:c])
    if Np > c * L:
        tail = np.zeros((L, m))
        tail[:N - c * L] = u[c * L:]
        np.matmul(A, tail.T[None], out=view[c:])
    return out


def _times_rows(A, R):
    """``A @ R`` for rows ``R`` (k, Np) of ``_padded`` length, in chunks of one shape."""
    k, Np = R.shape
    L = _CHUNK
    out = np.empty((A.shape[0], Np))
    np.matmul(A, R.reshape(k, Np // L, L).transpose(1, 0, 2),
              out=out.reshape(A.shape[0], Np // L, L).transpose(1, 0, 2))
    return out


class LinearRecursion:
    """Precomputed evaluator of ``x[k] = Phi x[k-1] + Bin u[k]``, ``y[k] = C x[k] + Dd u[k]``.

    Parameters
    ----------
    Phi : ndarray (n, n)
    Bin : ndarray (n, m)
    C : ndarray (p, n), optional
        Output map; the identity (outputs = states) when omitted.
    Dd : ndarray (p, m), optional
        Direct map from ``u[k]`` to ``y[k]``.

    Notes
    -----
    See the module docstring: the evaluation is by decoupled first-order sections, equal to
    the plain loop to rounding, and the same bit for bit whatever the block lengths.
    """

    def __init__(self, Phi, Bin, C=None, Dd=None):
        self.Phi = np.asarray(Phi, dtype=float)
        n = self.Phi.shape[0]
        if self.Phi.shape != (n, n):
            raise ValueError(f'Phi should be (n, n), got {self.Phi.shape}')
        Bin = np.asarray(Bin, dtype=float)
        self.Bin = Bin if Bin.ndim == 2 and Bin.shape[0] == n else Bin.reshape(n, -1)
        m = self.Bin.shape[1]
        C = np.eye(n) if C is None else np.asarray(C, dtype=float)
        self.C = C if C.ndim == 2 and C.shape[1] == n else C.reshape(-1, n)
        p = self.C.shape[0]
        self.Dd = np.zeros((p, m)) if Dd is None else np.asarray(Dd, dtype=float).reshape(p, m)
        self._cache = OrderedDict()
        self._split = None
        free = [i for grp in _groups(self.Phi) if not np.any(self.Bin[grp]) for i in grp]
        if free and len(free) < n:
            # states no input reaches: a recursion of their own, run only when they are
            # not zero (the compass's gyrosphere states under its product forcing)
            forced = np.array(sorted(set(range(n)) - set(free)))
            free = np.array(free)
            self._split = (forced, free)
            self._main = LinearRecursion(self.Phi[np.ix_(forced, forced)], self.Bin[forced],
                                         self.C[:, forced], self.Dd)
            self._free = LinearRecursion(self.Phi[np.ix_(free, free)],
                                         np.zeros((len(free), 0)), self.C[:, free])
            self.method = self._main.method
            return
        if n == 0:
            self.method = 'static'
            self._sections, left, basis = [], np.zeros((0, 0)), np.zeros((0, 0))
        else:
            self._sections, left, basis = _plan(self.Phi, _state_scale(self.Phi, self.Bin))
            self.method = ('modal' if all(not s.coupling for s in self._sections)
                           else 'coupled')
        self._left = left                       # real state rows = left @ x
        self._basis = basis                     # x = basis @ real state rows
        G = left @ self.Bin if n else np.zeros((0, m))          # real state rows' inputs
        H = self.C @ basis if n else np.zeros((p, 0))           # outputs from the rows
        if np.any(self.Dd):                     # Dd u rides along as extra rows
            G = np.vstack([G, self.Dd])
            H = np.hstack([H, np.eye(p)])
        self._G, self._H = G, H

    @property
    def order(self):
        return self.Phi.shape[0]

    def run(self, u, x0, return_states=False):
        """Advance from state ``x0`` (the state before ``u[0]``) through inputs ``u`` (N, m).

        Returns
        -------
        y : ndarray (N, p)
        x_last : ndarray (n,)
            State after the last input (``x0`` when ``N = 0``).
        states : ndarray (N, n)
            Only with ``return_states=True``.
        """
        u = np.asarray(u, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        m = self.Bin.shape[1]
        if u.ndim != 2 or u.shape[1] != m:
            raise ValueError(f'u should be (N, {m}), got {u.shape}')
        N = u.shape[0]
        n = self.order
        x0 = np.asarray(x0, dtype=float).reshape(n)
        if N == 0:
            out = (np.zeros((0, self.C.shape[0])), x0.copy())
            return out + (np.zeros((0, n)),) if return_states else out
        if self._split is not None:
            return self._run_split(u, x0, return_states)
        u = np.ascontiguousarray(u)
        state = self._initial(x0)
        if N <= _PIECE:
            y, X, rows, state = self._block(u, state, return_states)
            y = y.T
        else:
            # long inputs go by pieces: small temporaries are reused by the allocator,
            # where arrays of tens of MB come fresh from the system, page by page
            y = np.empty((N, self.C.shape[0]))
            X = np.empty((N, n)) if return_states else None
            for a in range(0, N, _PIECE):
                b = min(N, a + _PIECE)
                yb, Xb, rows, state = self._block(u[a:b], state, return_states)
                y[a:b] = yb.T
                if return_states:
                    X[a:b] = Xb.T
        nr = self._basis.shape[1]
        x_last = self._basis @ rows[:nr, -1] if n else x0.copy()
        self._remember(x_last, state)
        out = (y, x_last)
        return out + ((X.T if N <= _PIECE else X),) if return_states else out

    def _block(self, u, state, return_states):
        """One block: outputs (p, N) and states (n, N) (transposed), the sections' last
        column and their final state."""
        N = u.shape[0]
        rows = _times_columns(self._G, u)           # section inputs, then their states
        state = self._filter(rows, N, *state)
        y = _times_rows(self._H, rows)[:, :N]
        X = None
        if return_states:
            X = _times_rows(self._basis, rows[:self._basis.shape[1]])[:, :N]
        return y, X, rows[:, N - 1:N], state

    def _run_split(self, u, x0, return_states):
        forced, free = self._split
        N = u.shape[0]
        main = self._main.run(u, x0[forced], return_states)
        y = main[0]
        x_last = np.empty(self.order)
        x_last[forced] = main[1]
        if return_states:
            X = np.zeros((N, self.order))
            X[:, forced] = main[2]
        if np.any(x0[free]):
            part = self._free.run(np.zeros((N, 0)), x0[free], return_states)
            y = y + part[0]
            x_last[free] = part[1]
            if return_states:
                X[:, free] = part[2]
        else:
            x_last[free] = 0.0
        return (y, x_last, X) if return_states else (y, x_last)

    # -- sections -------------------------------------------------------------------
    def _initial(self, x0):
        """``lfilter`` initial conditions and last section values for the state ``x0``."""
        key = x0.tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        r = self._left @ x0 if self.order else np.zeros(0)
        zi, last = [], []
        for sec in self._sections:
            if sec.complex:
                s = complex(r[sec.rows[0]], r[sec.rows[1]])
            else:
                s = float(r[sec.rows[0]])
            zi.append(np.array([sec.pole * s]))
            last.append(s)
        return zi, last

    def _remember(self, x_last, state):
        self._cache[x_last.tobytes()] = state
        self._cache.move_to_end(x_last.tobytes())
        while len(self._cache) > _CACHE_SIZE:
            self._cache.popitem(last=False)

    def _filter(self, rows, N, zi, last):
        """Run every section in place on its input rows ``rows[:, :N]``.

        Returns the final conditions and the last values of the sections.
        """
        zf = [None] * len(self._sections)
        new_last = list(last)
        for j in range(len(self._sections) - 1, -1, -1):
            sec = self._sections[j]
            if sec.coupling:
                self._couple(rows, N, sec, last)
            if sec.complex:
                w = np.empty(N, dtype=complex)
                w.real = rows[sec.rows[0], :N]
                w.imag = rows[sec.rows[1], :N]
                s, zf[j] = _recurse(sec.a, w, zi[j])
                rows[sec.rows[0], :N] = s.real
                rows[sec.rows[1], :N] = s.imag
            else:
                s, zf[j] = _recurse(sec.a, rows[sec.rows[0], :N], zi[j])
                rows[sec.rows[0], :N] = s
            new_last[j] = s[-1]
        return zf, new_last

    def _couple(self, rows, N, sec, last):
        """Add ``sum_l K_l s_l[k-1]`` to the input rows of ``sec``, in real arithmetic.

        (numpy's complex product may fuse a multiply and an add in its vector loop but not
        in its scalar tail, which would make a sample's rounding depend on its position.)
        """
        prev, tmp = np.empty(N), np.empty(N)
        for li, K in sec.coupling:
            src = self._sections[li]
            vals = (last[li].real, last[li].imag) if src.complex else (last[li],)
            for c, (rl, v0) in enumerate(zip(src.rows, vals)):
                prev[0] = v0
                prev[1:] = rows[rl, :N - 1]
                for r, rj in enumerate(sec.rows):
                    if K[r, c] != 0.0:
                        np.multiply(prev, K[r, c], out=tmp)
                        np.add(rows[rj, :N], tmp, out=rows[rj, :N])

    # -- reference ------------------------------------------------------------------
    def _direct(self, u, x0, return_states):
        """The plain loop ``x = Phi x + Bin u[k]``: the reference for the sections."""
        u = np.asarray(u, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        N = u.shape[0]
        X = np.empty((N, self.order))
        x = np.asarray(x0, dtype=float).reshape(self.order)
        Bu = u @ self.Bin.T
        for k in range(N):
            x = self.Phi @ x + Bu[k]
            X[k] = x
        y = X @ self.C.T + u @ self.Dd.T
        out = (y, x.copy())
        return out + (X,) if return_states else out


def propagate(Phi, v, x0):
    """States ``x[k] = Phi x[k-1] + v[k]`` for ``k = 0..N-1`` from ``x[-1] = x0``; (N, n)."""
    v = np.asarray(v, dtype=float)
    n = v.shape[1]
    rec = LinearRecursion(Phi, np.eye(n))
    return rec.run(v, x0, return_states=True)[2]
