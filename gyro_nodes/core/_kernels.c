/*
 * Compiled inner loops of the simulations (gyro_nodes.core.kernel is the Python side).
 *
 * 1. A ziggurat sampler of the standard normal distribution (Marsaglia and Tsang, 2000;
 *    256 strips, 53-bit uniforms), drawing its bits from the bit generator of a
 *    numpy.random.Generator through its "BitGenerator" capsule, so that every stream is
 *    seeded and owned by the caller's Generator.
 * 2. One pass over N samples of the discrete linear system
 *
 *        x[k] = Phi x[k-1] + B u[k],    y[k] = C x[k] + D u[k]
 *
 *    whose input u[k] is either m fresh standard normals (the exact path) or a window of
 *    the last samples of one or two signals (the sampled path's interpolation stencil),
 *    optionally with the compass's product stage: the forcing theta'' gamma integrated
 *    by parts from this step's outputs, J[k], which is one more input of the next step.
 * 3. The exact Gaussian log-likelihood of a roll record under K angle-form components and
 *    its gradient (celerite's recursion and its reverse mode), the hot path of the roll
 *    identification (gyro_nodes.core.identify, whose module notes say why it is here).
 *
 * Determinism: every output is a fixed sequence of IEEE operations on the state carried
 * between calls, independent of N, of the alignment of the buffers and of the machine's
 * vector width (the products are vectorized across rows, never reassociated within a
 * row; every multiply-add is fused explicitly, by the FMA instruction or in software, and
 * the build keeps the compiler from fusing any other), so one call over N samples gives
 * bitwise the same numbers as any split of them into calls, on any machine.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

/* numpy/random/bitgen.h: the layout is part of numpy's documented C API. */
typedef struct bitgen {
    void *state;
    uint64_t (*next_uint64)(void *st);
    uint32_t (*next_uint32)(void *st);
    double (*next_double)(void *st);
    uint64_t (*next_raw)(void *st);
} bitgen_t;


/* Largest state, input and output dimensions (the suite's systems have at most 8). */
#define NMAX 32

/* ------------------------------------------------------------------------------------ */
/* Ziggurat                                                                             */
/* ------------------------------------------------------------------------------------ */
#define ZN 256
static double zx[ZN + 1]; /* strip edges: zx[0] = v / f(r), zx[1] = r, ..., zx[ZN] = 0 */
static double zf[ZN + 1]; /* f(zx[i]) = exp(-zx[i]^2 / 2) */
static double zw[ZN];     /* zx[i] / 2^53 */
static uint64_t zk[ZN];   /* fast-accept thresholds: m < zk[i] <=> m zw[i] < zx[i+1] */
static double zr, zv;     /* the tail's start and the common area of the strips */

static double gap_for(double r, double *x)
{
    /* Stack strips of area v(r) from the base; return how far the last one falls short
     * of the top, 1 - (v / x[ZN-1] + f(x[ZN-1])) (negative: the stack overshoots). */
    double fr = exp(-0.5 * r * r);
    double v = r * fr + sqrt(M_PI / 2.0) * erfc(r / M_SQRT2);
    x[0] = v / fr;
    x[1] = r;
    for (int i = 1; i < ZN - 1; i++) {
        double a = v / x[i] + exp(-0.5 * x[i] * x[i]);
        if (!(a < 1.0))
            return -1.0;
        x[i + 1] = sqrt(-2.0 * log(a));
    }
    return 1.0 - (v / x[ZN - 1] + exp(-0.5 * x[ZN - 1] * x[ZN - 1]));
}

static void zig_setup(void)
{
    /* The tail start r is the root of the gap (increasing in r), found by bisection to
     * the last bit, so that all ZN strips and the tail have the same area v. */
    double lo = 3.0, hi = 4.5;
    for (int it = 0; it < 200; it++) {
        double mid = 0.5 * (lo + hi);
        if (mid <= lo || mid >= hi)
            break;
        if (gap_for(mid, zx) < 0.0)
            lo = mid;
        else
            hi = mid;
    }
    zr = hi; /* gap >= 0: the top strip is v wide at most a few ulp more */
    gap_for(zr, zx);
    zx[ZN] = 0.0;
    zv = zr * exp(-0.5 * zr * zr) + sqrt(M_PI / 2.0) * erfc(zr / M_SQRT2);
    const double two53 = 9007199254740992.0;
    for (int i = 0; i <= ZN; i++)
        zf[i] = exp(-0.5 * zx[i] * zx[i]);
    for (int i = 0; i < ZN; i++) {
        zw[i] = zx[i] / two53;
        zk[i] = (uint64_t)floor(zx[i + 1] / zx[i] * two53);
    }
}

static inline double with_sign(double z, uint64_t sign)
{
    uint64_t b;
    memcpy(&b, &z, sizeof b);
    b |= sign << 63;
    memcpy(&z, &b, sizeof z);
    return z;
}

static inline double open_uniform(bitgen_t *bg)
{
    /* uniform on (0, 1] */
    return (double)((bg->next_uint64(bg->state) >> 11) + 1) * (1.0 / 9007199254740992.0);
}

static inline double zig_normal(bitgen_t *bg)
{
    for (;;) {
        uint64_t r = bg->next_uint64(bg->state);
        unsigned i = (unsigned)(r & 0xff);    /* strip: bits 0-7 */
        uint64_t sign = (r >> 8) & 1;         /* sign: bit 8 */
        uint64_t m = r >> 11;                 /* position in the strip: bits 11-63 */
        double z = (double)m * zw[i];
        if (m < zk[i])
            return with_sign(z, sign);
        if (i == 0) {
            /* the tail beyond r (Marsaglia, 1964) */
            double a, b;
            do {
                a = -log(open_uniform(bg)) / zr;
                b = -log(open_uniform(bg));
            } while (b + b < a * a);
            return with_sign(zr + a, sign);
        }
        double u = bg->next_double(bg->state);
        if (zf[i] + u * (zf[i + 1] - zf[i]) < exp(-0.5 * z * z))
            return with_sign(z, sign);
    }
}

static bitgen_t *get_bitgen(PyObject *capsule)
{
    if (!PyCapsule_IsValid(capsule, "BitGenerator")) {
        PyErr_SetString(PyExc_ValueError, "expected the capsule of a numpy BitGenerator "
                                          "(numpy.random.Generator().bit_generator.capsule)");
        return NULL;
    }
    return (bitgen_t *)PyCapsule_GetPointer(capsule, "BitGenerator");
}

/* ------------------------------------------------------------------------------------ */
/* Buffers                                                                              */
/* ------------------------------------------------------------------------------------ */
typedef struct {
    Py_buffer view;
    int held;
} buf_t;

static int take(PyObject *obj, buf_t *b, Py_ssize_t count, size_t size, int writable,
                const char *what)
{
    int flags = PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0);
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0)
        return -1;
    b->held = 1;
    if (b->view.len < count * (Py_ssize_t)size) {
        PyErr_Format(PyExc_ValueError, "%s: needs %zd items of %zu bytes, got %zd bytes",
                     what, count, size, b->view.len);
        return -1;
    }
    return 0;
}

/* A one-dimensional float64 signal of at least n samples, with any stride. */
static int take_signal(PyObject *obj, buf_t *b, Py_ssize_t n)
{
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_STRIDED_RO | PyBUF_FORMAT) < 0)
        return -1;
    b->held = 1;
    if (b->view.ndim != 1 || b->view.itemsize != sizeof(double) ||
        (b->view.format != NULL && strcmp(b->view.format, "d") != 0) ||
        b->view.strides[0] % (Py_ssize_t)sizeof(double) != 0 || b->view.shape[0] < n) {
        PyErr_Format(PyExc_ValueError, "signal: needs a 1-d float64 array of %zd samples", n);
        return -1;
    }
    return 0;
}

static void release(buf_t *b)
{
    if (b->held) {
        PyBuffer_Release(&b->view);
        b->held = 0;
    }
}

#define DBL(b) ((double *)(b).view.buf)

/* ------------------------------------------------------------------------------------ */
/* The linear pass                                                                      */
/* ------------------------------------------------------------------------------------ */
/* Four rows at a time: each row's sum is still taken in the order j = 0, 1, ... (the
 * lanes are rows, never parts of one sum), so the vector width changes no bit. */
typedef double v4d __attribute__((vector_size(32)));

static inline v4d load4(const double *p)
{
    v4d v;
    memcpy(&v, p, sizeof v);
    return v;
}

static inline void store4(double *p, v4d v) { memcpy(p, &v, sizeof v); }

/* a + c v, each lane rounded once (a fused multiply-add): the same bits on every machine,
 * in one instruction where the CPU has FMA (run_pass_fma), in software where not. */
static inline __attribute__((always_inline)) v4d madd4(v4d a, v4d c, double v)
{
    v4d r;
    for (int i = 0; i < 4; i++)
        r[i] = __builtin_fma(c[i], v, a[i]);
    return r;
}


/* The stacked step z = S [u; x], in blocks of four rows of z. A block keeps only the
 * columns of S that are not zero on its rows, each as an index and four values: first
 * those of the inputs (indices into u), which do not depend on the previous step and are
 * summed first; then those of the states (indices into the previous step's z, where the
 * state rows are), on the recursion's critical path, in two interleaved partial sums.
 * Each row's sum is taken in one fixed order (the lanes are rows, never parts of one
 * sum), so the vector width changes no bit. */
typedef struct {
    int nb;             /* blocks */
    const int *nu, *nx; /* per block: input and state entries */
    const int *col;     /* entries' indices, block after block */
    const double *val;  /* entries' four values */
} blocks_t;

static inline void step_blocks(const blocks_t *B, const double *restrict u,
                               const double *restrict zold, double *restrict z)
{
    const int *restrict col = B->col;
    const double *restrict val = B->val;
    for (int b = 0; b < B->nb; b++) {
        v4d ae = {0.0, 0.0, 0.0, 0.0}, ao = ae;
        const int nu = B->nu[b], nx = B->nx[b];
        for (int e = 0; e < nu; e++)
            ae = madd4(ae, load4(val + 4 * e), u[col[e]]);
        col += nu;
        val += 4 * nu;
        /* ae = (inputs) + x_0 + x_2 + ..., ao = x_1 + x_3 + ... */
        int e = 0;
        if (nx >= 2) {
            ae = madd4(ae, load4(val), zold[col[0]]);
            ao = madd4(ao, load4(val + 4), zold[col[1]]);
            for (e = 2; e + 1 < nx; e += 2) {
                ae = madd4(ae, load4(val + 4 * e), zold[col[e]]);
                ao = madd4(ao, load4(val + 4 * e + 4), zold[col[e + 1]]);
            }
        }
        if (e < nx)
            ae = madd4(ae, load4(val + 4 * e), zold[col[e]]);
        col += nx;
        val += 4 * nx;
        store4(z + 4 * b, nx >= 2 ? ae + ao : ae);
    }
}

/* The same step for at most four blocks, on the dense columns of S: each input or state
 * value is broadcast once for all blocks, whose sums stay in registers. A column adds to
 * a block only where it is not zero there (mask: a bit per block), which changes no sum
 * but keeps a block from waiting for values it does not use (the compass's tilt rows
 * would otherwise wait for the azimuth states and the forcing J). Each row's sum is taken
 * in the same fixed order as above. */
#define MAXDENSE 4
static inline __attribute__((always_inline)) void
step_dense(const double *restrict S, const int *restrict mask, int mi, int n,
           const int *restrict xrow, const int NB, const double *restrict u,
           const double *restrict zold, double *restrict z)
{
    v4d a[MAXDENSE], o[MAXDENSE];
    for (int b = 0; b < NB; b++) {
        a[b] = (v4d){0.0, 0.0, 0.0, 0.0};
        o[b] = a[b];
    }
    const double *restrict c = S;
    for (int j = 0; j < mi; j++, c += 4 * NB) {
        const double v = u[j];
        const int mk = mask[j];
        for (int b = 0; b < NB; b++)
            if (mk >> b & 1)
                a[b] = madd4(a[b], load4(c + 4 * b), v);
    }
    mask += mi;
    int j = 0;
    for (; j + 1 < n; j += 2, c += 8 * NB) {
        const double v0 = zold[xrow[j]], v1 = zold[xrow[j + 1]];
        const int m0 = mask[j], m1 = mask[j + 1];
        for (int b = 0; b < NB; b++) {
            if (m0 >> b & 1)
                a[b] = madd4(a[b], load4(c + 4 * b), v0);
            if (m1 >> b & 1)
                o[b] = madd4(o[b], load4(c + 4 * NB + 4 * b), v1);
        }
    }
    if (j < n) {
        const double v0 = zold[xrow[j]];
        const int m0 = mask[j];
        for (int b = 0; b < NB; b++)
            if (m0 >> b & 1)
                a[b] = madd4(a[b], load4(c + 4 * b), v0);
    }
    for (int b = 0; b < NB; b++)
        store4(z + 4 * b, a[b] + o[b]);
}

typedef struct {
    int n, m;            /* states, inputs */
    blocks_t S;          /* rows of z: the new state and the outputs, in the order below */
    const double *dense; /* or, for at most MAXDENSE blocks, S's mi + n dense columns */
    const int *mask;     /* and for each, the blocks where it is not zero */
    int mi;              /* inputs of the step: m, and J with a product stage */
    const int *xrow;     /* x[i] = z[xrow[i]] */
    const int *yrow;     /* y[i] = z[yrow[i]] + ycoef[i] ext[yext[i]] (when yext[i] >= 0) */
    const int *yext;     /* ext: z, then u */
    const double *ycoef;
    bitgen_t *bg;        /* noise input, or NULL */
    int q;               /* signals per sample (window input) */
    const double *sig[2];
    Py_ssize_t sst[2];   /* their strides, in doubles */
    int nout;
    double *out[4];
    int out_first[4], out_cols[4];
    /* product stage: J from outputs i_rate (or, if < 0, the second signal), i_g, i_gd;
     * it is input m of the next step, and cJ J is added to this step's outputs */
    int prod;
    const double *cJ;
    double c_v, dt;
    int left_point;      /* J = gamma[k-1] (w[k] - w[k-1]) instead (the Ito product) */
    int i_rate, i_g, i_gd;
} pass_t;

/* Sample k's outputs into their buffers: y[i] = z[yrow[i]], plus ycoef[i] times a state
 * or an input for a derived output, plus cJ[i] J with a product stage. */
static inline __attribute__((always_inline)) void
put_outputs(const pass_t *s, Py_ssize_t k, const double *restrict z, const double *restrict u,
            int nb, double J)
{
    for (int o = 0; o < s->nout; o++) {
        double *restrict dst = s->out[o] + (size_t)k * s->out_cols[o];
        const int f = s->out_first[o];
        for (int j = 0; j < s->out_cols[o]; j++) {
            double v = z[s->yrow[f + j]];
            const int e = s->yext[f + j];
            if (e >= 0)
                v += s->ycoef[f + j] * (e < 4 * nb ? z[e] : u[e - 4 * nb]);
            dst[j] = s->prod ? v + s->cJ[f + j] * J : v;
        }
    }
}

static inline __attribute__((always_inline)) void
run_impl(const pass_t *s, Py_ssize_t N, double *restrict x, double *restrict win,
         double *restrict prev, const int NB)
{
    double u[NMAX + 5], zbuf[2][4 * NMAX];
    const int n = s->n, m = s->m, q = s->q, nb = s->S.nb;
    const int *restrict xrow = s->xrow, *restrict yrow = s->yrow;
    double *zold = zbuf[0], *z = zbuf[1];
    /* the product's J[k] = (A[k] - A[k-1]) - (B[k] + B[k-1]), with A = (c_v/2 w + g) w
     * and B = dt/2 w g' (the by-parts formula, see ProductStage) */
    const double hcv = 0.5 * s->c_v, hdt = 0.5 * s->dt;
    const int ir = s->prod && s->i_rate >= 0 ? yrow[s->i_rate] : -1;
    const int ig = s->prod ? yrow[s->i_g] : 0, igd = s->prod ? yrow[s->i_gd] : 0;
    double Ap = 0.0, Bp = 0.0;
    for (int j = 0; j < 4 * nb; j++)
        zold[j] = 0.0;
    for (int j = 0; j < n; j++)
        zold[xrow[j]] = x[j];
    if (s->bg == NULL)
        for (int j = 0; j < m; j++)
            u[j] = win[j];
    if (s->prod) {
        Ap = prev[0];
        Bp = prev[1];
        u[m] = prev[2];
    }
    for (Py_ssize_t k = 0; k < N; k++) {
        if (s->bg != NULL) {
            for (int j = 0; j < m; j++)
                u[j] = zig_normal(s->bg);
        } else if (m == 4 && q == 2) {
            u[0] = u[2];
            u[1] = u[3];
            u[2] = s->sig[0][k * s->sst[0]];
            u[3] = s->sig[1][k * s->sst[1]];
        } else if (m == 4 && q == 1) {
            u[0] = u[1];
            u[1] = u[2];
            u[2] = u[3];
            u[3] = s->sig[0][k * s->sst[0]];
        } else if (m) {
            for (int j = 0; j + q < m; j++)
                u[j] = u[j + q];
            u[m - q] = s->sig[0][k * s->sst[0]];
            if (q == 2)
                u[m - 1] = s->sig[1][k * s->sst[1]];
        }
        if (NB)
            step_dense(s->dense, s->mask, s->mi, n, xrow, NB, u, zold, z);
        else
            step_blocks(&s->S, u, zold, z);
        if (s->prod) {
            /* the sampled theta' is the window's last value */
            const double rate = ir >= 0 ? z[ir] : (q == 2 ? u[m - 1] : 0.0);
            double J;
            if (s->left_point) {
                /* carried: Ap = w[k-1], Bp = g[k-1] */
                J = (s->c_v * Ap + Bp) * (rate - Ap);
                Ap = rate;
                Bp = z[ig];
            } else {
                const double A = (hcv * rate + z[ig]) * rate;
                const double B = hdt * rate * z[igd];
                J = (A - Ap) - (B + Bp);
                Ap = A;
                Bp = B;
            }
            u[m] = J;
            put_outputs(s, k, z, u, nb, J);
        } else {
            put_outputs(s, k, z, u, nb, 0.0);
        }
        double *t = zold;
        zold = z;
        z = t;
    }
    for (int j = 0; j < n; j++)
        x[j] = zold[xrow[j]];
    if (s->bg == NULL)
        for (int j = 0; j < m; j++)
            win[j] = u[j];
    if (s->prod) {
        prev[0] = Ap;
        prev[1] = Bp;
        prev[2] = u[m];
    }
}

#define RUN_SWITCH                                                                   \
    switch (s->dense != NULL ? s->S.nb : 0) {                                        \
    case 1:                                                                          \
        run_impl(s, N, x, win, prev, 1);                                             \
        break;                                                                       \
    case 2:                                                                          \
        run_impl(s, N, x, win, prev, 2);                                             \
        break;                                                                       \
    case 3:                                                                          \
        run_impl(s, N, x, win, prev, 3);                                             \
        break;                                                                       \
    case 4:                                                                          \
        run_impl(s, N, x, win, prev, 4);                                             \
        break;                                                                       \
    default:                                                                         \
        run_impl(s, N, x, win, prev, 0);                                             \
    }

static void run_pass_generic(const pass_t *s, Py_ssize_t N, double *restrict x,
                             double *restrict win, double *restrict prev)
{
    RUN_SWITCH
}

#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
#define HAVE_FMA_PASS 1
__attribute__((target("avx2,fma"))) static void
run_pass_fma(const pass_t *s, Py_ssize_t N, double *restrict x, double *restrict win,
             double *restrict prev)
{
    RUN_SWITCH
}
#endif

static void run_pass(const pass_t *s, Py_ssize_t N, double *restrict x, double *restrict win,
                     double *restrict prev)
{
#ifdef HAVE_FMA_PASS
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
        run_pass_fma(s, N, x, win, prev);
        return;
    }
#endif
    run_pass_generic(s, N, x, win, prev);
}

PyDoc_STRVAR(run_doc,
"run(n, m, P, nu, nx, col, val, xrow, yrow, x, N, noise, win, q, sigs, outs, prod)\n--\n\n"
"Advance the linear system N samples. See gyro_nodes/core/kernel.py, which builds the\n"
"arguments; this function checks every buffer's size and every index, not their meaning.");

static int check_index(const int *idx, Py_ssize_t count, int bound, const char *what)
{
    for (Py_ssize_t i = 0; i < count; i++)
        if (idx[i] < 0 || idx[i] >= bound) {
            PyErr_Format(PyExc_ValueError, "run: %s index %d out of range", what, idx[i]);
            return -1;
        }
    return 0;
}

#define INTS(b) ((const int *)(b).view.buf)

static PyObject *py_run(PyObject *self, PyObject *args)
{
    int n, m, P, q;
    Py_ssize_t N;
    PyObject *onu, *onx, *ocol, *oval, *odense, *omask, *oxrow, *oyrow, *oyext, *oycoef, *ox,
        *onoise, *owin, *osigs, *oouts, *oprod;
    if (!PyArg_ParseTuple(args, "iiiOOOOOOOOOOOnOOiOOO", &n, &m, &P, &onu, &onx, &ocol, &oval,
                          &odense, &omask, &oxrow, &oyrow, &oyext, &oycoef, &ox, &N, &onoise,
                          &owin, &q, &osigs, &oouts, &oprod))
        return NULL;
    if (n < 0 || n > NMAX || m < 0 || m > NMAX + 4 || P < 0 || P > NMAX || N < 0) {
        PyErr_SetString(PyExc_ValueError, "run: dimensions out of range");
        return NULL;
    }
    pass_t s;
    memset(&s, 0, sizeof s);
    s.n = n;
    s.m = m;
    s.q = q;
    int nb = 0;
    buf_t bnu, bnx, bcol, bval, bdense, bmask, bxrow, byrow, byext, bycoef, bx, bwin, bsig[2],
        bout[4], bcJ, bprev;
    buf_t *all[] = {&bnu, &bnx, &bcol, &bval, &bdense, &bmask, &bxrow, &byrow, &byext, &bycoef,
                    &bx, &bwin, &bsig[0], &bsig[1], &bout[0], &bout[1], &bout[2], &bout[3],
                    &bcJ, &bprev};
    const int nall = (int)(sizeof all / sizeof all[0]);
    for (int i = 0; i < nall; i++)
        all[i]->held = 0;
    PyObject *result = NULL;
    if (take(onu, &bnu, 0, sizeof(int), 0, "nu") < 0)
        goto done;
    nb = (int)(bnu.view.len / (Py_ssize_t)sizeof(int));
    s.S.nb = nb;
    if (nb > NMAX || 4 * nb < n) {
        PyErr_SetString(PyExc_ValueError, "run: number of blocks out of range");
        goto done;
    }
    if (take(onx, &bnx, nb, sizeof(int), 0, "nx") < 0 ||
        take(oxrow, &bxrow, n, sizeof(int), 0, "xrow") < 0 ||
        take(oyrow, &byrow, P, sizeof(int), 0, "yrow") < 0 ||
        take(oyext, &byext, P, sizeof(int), 0, "yext") < 0 ||
        take(oycoef, &bycoef, P, sizeof(double), 0, "ycoef") < 0 ||
        take(ox, &bx, n, sizeof(double), 1, "x") < 0)
        goto done;
    Py_ssize_t entries = 0;
    for (int b = 0; b < nb; b++) {
        int cu = INTS(bnu)[b], cx = INTS(bnx)[b];
        if (cu < 0 || cu > m + 1 || cx < 0 || cx > n) {
            PyErr_SetString(PyExc_ValueError, "run: block entries out of range");
            goto done;
        }
        entries += cu + cx;
    }
    if (take(ocol, &bcol, entries, sizeof(int), 0, "col") < 0 ||
        take(oval, &bval, 4 * entries, sizeof(double), 0, "val") < 0)
        goto done;
    {
        const int *c = INTS(bcol);
        for (int b = 0; b < nb; b++) {
            int cu = INTS(bnu)[b], cx = INTS(bnx)[b];
            if (check_index(c, cu, m + (oprod != Py_None), "input") < 0 ||
                check_index(c + cu, cx, 4 * nb, "state") < 0)
                goto done;
            c += cu + cx;
        }
    }
    if (
        check_index(INTS(bxrow), n, 4 * nb, "state row") < 0 ||
        check_index(INTS(byrow), P, 4 * nb, "output row") < 0)
        goto done;
    s.mi = m + (oprod != Py_None);
    if (odense != Py_None) {
        if (nb > MAXDENSE) {
            PyErr_SetString(PyExc_ValueError, "run: too many blocks for the dense step");
            goto done;
        }
        if (take(odense, &bdense, (Py_ssize_t)(s.mi + n) * 4 * nb, sizeof(double), 0,
                 "dense") < 0 ||
            take(omask, &bmask, s.mi + n, sizeof(int), 0, "mask") < 0)
            goto done;
        s.dense = DBL(bdense);
        s.mask = INTS(bmask);
    }
    s.S.nu = INTS(bnu);
    s.S.nx = INTS(bnx);
    s.S.col = INTS(bcol);
    s.S.val = DBL(bval);
    s.xrow = INTS(bxrow);
    s.yrow = INTS(byrow);
    s.yext = INTS(byext);
    s.ycoef = DBL(bycoef);
    for (int i = 0; i < P; i++)
        if (s.yext[i] < -1 || s.yext[i] >= 4 * nb + m + (oprod != Py_None)) {
            PyErr_SetString(PyExc_ValueError, "run: yext index out of range");
            goto done;
        }
    if (onoise != Py_None) {
        s.bg = get_bitgen(onoise);
        if (s.bg == NULL)
            goto done;
    } else {
        if (take(owin, &bwin, m, sizeof(double), 1, "win") < 0)
            goto done;
        if (!PyTuple_Check(osigs) || PyTuple_GET_SIZE(osigs) != (m ? q : 0) ||
            (m && (q < 1 || q > 2 || m % q != 0))) {
            PyErr_SetString(PyExc_ValueError, "run: sigs should be a tuple of q signals");
            goto done;
        }
        for (int i = 0; i < PyTuple_GET_SIZE(osigs); i++) {
            if (take_signal(PyTuple_GET_ITEM(osigs, i), &bsig[i], N) < 0)
                goto done;
            s.sig[i] = DBL(bsig[i]);
            s.sst[i] = bsig[i].view.ndim ? bsig[i].view.strides[0] / (Py_ssize_t)sizeof(double)
                                         : 1;
        }
    }
    if (!PyTuple_Check(oouts) || PyTuple_GET_SIZE(oouts) > 4) {
        PyErr_SetString(PyExc_ValueError, "run: outs should be a tuple of at most 4");
        goto done;
    }
    s.nout = (int)PyTuple_GET_SIZE(oouts);
    for (int o = 0; o < s.nout; o++) {
        PyObject *item = PyTuple_GET_ITEM(oouts, o), *ob;
        int first, cols;
        if (!PyArg_ParseTuple(item, "Oii", &ob, &first, &cols))
            goto done;
        if (first < 0 || cols < 0 || first + cols > P) {
            PyErr_SetString(PyExc_ValueError, "run: output rows out of range");
            goto done;
        }
        if (take(ob, &bout[o], N * cols, sizeof(double), 1, "out") < 0)
            goto done;
        s.out[o] = DBL(bout[o]);
        s.out_first[o] = first;
        s.out_cols[o] = cols;
    }
    if (oprod != Py_None) {
        PyObject *ocJ, *oprev;
        if (!PyArg_ParseTuple(oprod, "OOddiiip", &ocJ, &oprev, &s.c_v, &s.dt, &s.i_rate,
                              &s.i_g, &s.i_gd, &s.left_point))
            goto done;
        if (s.i_rate >= P || s.i_g < 0 || s.i_g >= P || s.i_gd < 0 || s.i_gd >= P) {
            PyErr_SetString(PyExc_ValueError, "run: product stage out of range");
            goto done;
        }
        if (take(ocJ, &bcJ, P, sizeof(double), 0, "cJ") < 0 ||
            take(oprev, &bprev, 3, sizeof(double), 1, "prev") < 0)
            goto done;
        s.prod = 1;
        s.cJ = DBL(bcJ);
    }
    Py_BEGIN_ALLOW_THREADS
    run_pass(&s, N, DBL(bx), s.bg ? NULL : DBL(bwin), s.prod ? DBL(bprev) : NULL);
    Py_END_ALLOW_THREADS
    Py_INCREF(Py_None);
    result = Py_None;
done:
    for (int i = 0; i < nall; i++)
        release(all[i]);
    return result;
}

static void fill_normals(bitgen_t *bg, double *out, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++)
        out[i] = zig_normal(bg);
}

PyDoc_STRVAR(normals_doc,
"normals(capsule, out)\n--\n\n"
"Fill the float64 buffer out with standard normals drawn by the ziggurat from the bit\n"
"generator behind capsule (numpy.random.BitGenerator.capsule). Hold the bit\n"
"generator's lock around the call.");

static PyObject *py_normals(PyObject *self, PyObject *args)
{
    PyObject *cap, *oout;
    if (!PyArg_ParseTuple(args, "OO", &cap, &oout))
        return NULL;
    bitgen_t *bg = get_bitgen(cap);
    if (bg == NULL)
        return NULL;
    buf_t b;
    if (take(oout, &b, 0, sizeof(double), 1, "out") < 0) {
        release(&b);
        return NULL;
    }
    Py_ssize_t n = b.view.len / (Py_ssize_t)sizeof(double);
    Py_BEGIN_ALLOW_THREADS
    fill_normals(bg, DBL(b), n);
    Py_END_ALLOW_THREADS
    release(&b);
    Py_RETURN_NONE;
}

PyDoc_STRVAR(tables_doc,
"ziggurat_tables() -> (r, v, x, f)\n--\n\n"
"The ziggurat's tail start r, strip area v, strip edges x (257) and f(x) = exp(-x^2/2).");

static PyObject *py_tables(PyObject *self, PyObject *noargs)
{
    PyObject *xs = PyList_New(ZN + 1), *fs = PyList_New(ZN + 1);
    if (xs == NULL || fs == NULL) {
        Py_XDECREF(xs);
        Py_XDECREF(fs);
        return NULL;
    }
    for (int i = 0; i <= ZN; i++) {
        PyList_SET_ITEM(xs, i, PyFloat_FromDouble(zx[i]));
        PyList_SET_ITEM(fs, i, PyFloat_FromDouble(zf[i]));
    }
    return Py_BuildValue("ddNN", zr, zv, xs, fs);
}

/* ------------------------------------------------------------------------------------ */
/* Exact Gaussian log-likelihood of a sum of angle-form components and its gradient    */
/* ------------------------------------------------------------------------------------ */
/*
 * The celerite factorization (Foreman-Mackey et al. 2017; celerite2's "factor" and
 * "solve_lower") of K(t_n, t_m) = sum_i e^{-mu_i |t_n - t_m|} (D_i cos lam_i (t_n - t_m) +
 * b_i sin lam_i |t_n - t_m|), b_i = D_i mu_i / lam_i, plus a white noise on the diagonal,
 * with J = 2K semiseparable columns
 *
 *     U[n] = (D cos + b sin, D sin - b cos)(lam t_n),  V[n] = (cos, sin)(lam t_n),
 *     c = (mu, mu),  a[n] = noise + sum_i D_i,
 *
 *     S[n] = P[n] (S[n-1] + d[n-1] W[n-1] W[n-1]') P[n],  P[n] = diag(e^{-c (t_n - t_n-1)}),
 *     s = S[n] U[n],  d[n] = a[n] - U[n]'s,  W[n] = (V[n] - s) / d[n],
 *     F[n] = P[n] (F[n-1] + W[n-1] z[n-1]),  z[n] = y[n] - U[n]'F[n],
 *
 *     log L = -1/2 sum z^2/d - 1/2 sum log d - N/2 log(2 pi),
 *
 * and its gradient in (log D_i, log mu_i, log lam_i, log noise) by reverse mode through
 * the same recursion (Foreman-Mackey 2018, "Scalable backpropagation for Gaussian
 * processes using celerite"), written out for these coefficients, in O(N J^2). The
 * forward pass stores S, V, F, W, d, z of every sample (N (J^2 + 3J + 2) doubles, a
 * caller's buffer); the value alone needs none of it.
 */
#define CEL_JMAX 16

typedef struct {
    Py_ssize_t N;
    int K, J;
    const double *t, *y, *D, *mu, *lam;
    double noise;
    double *S, *V, *F, *W, *d, *z; /* storage of the forward pass, or NULL */
} cel_t;

static inline void cel_uv(const cel_t *c, Py_ssize_t n, const double *b, double *U, double *V)
{
    for (int i = 0; i < c->K; i++) {
        double ph = c->lam[i] * c->t[n];
        double co = cos(ph), si = sin(ph);
        V[2 * i] = co;
        V[2 * i + 1] = si;
        U[2 * i] = c->D[i] * co + b[i] * si;
        U[2 * i + 1] = c->D[i] * si - b[i] * co;
    }
}

/* Forward pass: returns log L, or -inf where the matrix is not positive definite. */
static double cel_forward(const cel_t *c)
{
    const int J = c->J, K = c->K;
    double S[CEL_JMAX * CEL_JMAX], F[CEL_JMAX], U[CEL_JMAX], V[CEL_JMAX], W[CEL_JMAX];
    double s[CEL_JMAX], p[CEL_JMAX], b[CEL_JMAX / 2];
    double a = c->noise, sum_q = 0.0, sum_logd = 0.0, dprev = 0.0, zprev = 0.0;
    for (int i = 0; i < K; i++) {
        a += c->D[i];
        b[i] = c->D[i] * c->mu[i] / c->lam[i];
    }
    memset(S, 0, sizeof(S));
    memset(F, 0, sizeof(F));
    memset(W, 0, sizeof(W));
    for (Py_ssize_t n = 0; n < c->N; n++) {
        cel_uv(c, n, b, U, V);
        if (n) {
            double dt = c->t[n] - c->t[n - 1];
            for (int i = 0; i < K; i++)
                p[2 * i] = p[2 * i + 1] = exp(-c->mu[i] * dt);
            for (int j = 0; j < J; j++) {
                F[j] = p[j] * (F[j] + W[j] * zprev);
                for (int k = j; k < J; k++) {
                    double m = p[j] * (S[j * J + k] + dprev * W[j] * W[k]) * p[k];
                    S[j * J + k] = m;
                    S[k * J + j] = m;
                }
            }
        }
        double dn = a, zn = c->y[n];
        for (int j = 0; j < J; j++) {
            double acc = 0.0;
            for (int k = 0; k < J; k++)
                acc += S[j * J + k] * U[k];
            s[j] = acc;
            dn -= U[j] * acc;
            zn -= U[j] * F[j];
        }
        if (!(dn > 0.0) || !isfinite(dn))
            return -INFINITY;
        for (int j = 0; j < J; j++)
            W[j] = (V[j] - s[j]) / dn;
        if (c->S != NULL) {
            memcpy(c->S + n * J * J, S, sizeof(double) * J * J);
            memcpy(c->V + n * J, V, sizeof(double) * J);
            memcpy(c->F + n * J, F, sizeof(double) * J);
            memcpy(c->W + n * J, W, sizeof(double) * J);
            c->d[n] = dn;
            c->z[n] = zn;
        }
        sum_q += zn * zn / dn;
        sum_logd += log(dn);
        dprev = dn;
        zprev = zn;
    }
    return -0.5 * sum_q - 0.5 * sum_logd - 0.5 * (double)c->N * log(2.0 * M_PI);
}

/* Reverse pass over the stored forward pass: grad (3K + 1) in the log-parameters. */
static void cel_reverse(const cel_t *c, double *grad)
{
    const int J = c->J, K = c->K;
    double gS[CEL_JMAX * CEL_JMAX], gF[CEL_JMAX], bS[CEL_JMAX * CEL_JMAX], bF[CEL_JMAX];
    double U[CEL_JMAX], bU[CEL_JMAX], bW[CEL_JMAX], bs[CEL_JMAX], s[CEL_JMAX];
    double p[CEL_JMAX], b[CEL_JMAX / 2];
    double gD[CEL_JMAX / 2], gb[CEL_JMAX / 2], gc[CEL_JMAX / 2], gl[CEL_JMAX / 2];
    double ga = 0.0;
    for (int i = 0; i < K; i++) {
        b[i] = c->D[i] * c->mu[i] / c->lam[i];
        gD[i] = gb[i] = gc[i] = gl[i] = 0.0;
    }
    memset(gS, 0, sizeof(gS));
    memset(gF, 0, sizeof(gF));
    for (Py_ssize_t n = c->N - 1; n >= 0; n--) {
        const double *S = c->S + n * J * J, *V = c->V + n * J, *F = c->F + n * J;
        const double *W = c->W + n * J;
        const double dn = c->d[n], zn = c->z[n], tn = c->t[n];
        for (int i = 0; i < K; i++) {
            double co = V[2 * i], si = V[2 * i + 1];
            U[2 * i] = c->D[i] * co + b[i] * si;
            U[2 * i + 1] = c->D[i] * si - b[i] * co;
        }
        /* z[n], d[n], W[n] feed the loss and the step n + 1 (through gF, gS) */
        double bz = -zn / dn, bd = 0.5 * zn * zn / (dn * dn) - 0.5 / dn, wbw = 0.0;
        for (int j = 0; j < J; j++) {
            double gw = 0.0;
            for (int k = 0; k < J; k++)
                gw += gS[j * J + k] * W[k];
            bz += W[j] * gF[j];
            bd += W[j] * gw;
            bW[j] = zn * gF[j] + 2.0 * dn * gw;
        }
        for (int j = 0; j < J; j++)
            wbw += W[j] * bW[j];
        bd -= wbw / dn;                           /* W = (V - s) / d */
        for (int j = 0; j < J; j++) {
            double acc = 0.0;
            for (int k = 0; k < J; k++)
                acc += S[j * J + k] * U[k];
            s[j] = acc;
            bs[j] = -bW[j] / dn - bd * U[j];      /* d = a - U's */
        }
        ga += bd;
        for (int j = 0; j < J; j++) {
            double acc = 0.0;
            for (int k = 0; k < J; k++)
                acc += S[j * J + k] * bs[k];
            bU[j] = -bd * s[j] + acc - bz * F[j]; /* z = y - U'F */
            bF[j] = gF[j] - bz * U[j];
            for (int k = 0; k < J; k++)
                bS[j * J + k] = gS[j * J + k] + 0.5 * (bs[j] * U[k] + U[j] * bs[k]);
        }
        /* U and V in the parameters */
        for (int i = 0; i < K; i++) {
            double co = V[2 * i], si = V[2 * i + 1], u0 = bU[2 * i], u1 = bU[2 * i + 1];
            double v0 = bW[2 * i] / dn, v1 = bW[2 * i + 1] / dn;   /* bV = bW / d */
            gD[i] += u0 * co + u1 * si;
            gb[i] += u0 * si - u1 * co;
            gl[i] += tn * (u0 * (b[i] * co - c->D[i] * si) + u1 * (c->D[i] * co + b[i] * si)
                           - v0 * si + v1 * co);
        }
        if (n == 0)
            break;
        /* S[n] = P M P, F[n] = P X: the decay's parameters, and the adjoints of step n-1 */
        double dt = tn - c->t[n - 1];
        for (int i = 0; i < K; i++)
            p[2 * i] = p[2 * i + 1] = exp(-c->mu[i] * dt);
        for (int j = 0; j < J; j++) {
            double acc = bF[j] * F[j];
            for (int k = 0; k < J; k++)
                acc += 2.0 * bS[j * J + k] * S[j * J + k];
            gc[j / 2] -= dt * acc;
            gF[j] = p[j] * bF[j];
            for (int k = 0; k < J; k++)
                gS[j * J + k] = p[j] * bS[j * J + k] * p[k];
        }
    }
    for (int i = 0; i < K; i++) {
        double D = c->D[i], mu = c->mu[i], lam = c->lam[i];
        grad[3 * i] = (ga + gD[i] + gb[i] * mu / lam) * D;
        grad[3 * i + 1] = (gc[i] + gb[i] * D / lam) * mu;
        grad[3 * i + 2] = (gl[i] - gb[i] * D * mu / (lam * lam)) * lam;
    }
    grad[3 * K] = ga * c->noise;
}

PyDoc_STRVAR(celerite_doc,
"celerite_loglike(t, y, D, mu, lam, noise, work, grad) -> log L\n--\n\n"
"Exact Gaussian log-likelihood of y (N) at increasing stamps t (N) under the sum of K\n"
"angle-form components (D, mu, lam: K each, K <= 8) plus a white noise of variance noise,\n"
"by the celerite recursion in O(N K^2); -inf where the covariance is not positive\n"
"definite. With grad (a writable float64 buffer of 3K + 1) and work (writable, N (J^2 +\n"
"3J + 2) float64, J = 2K), also the gradient in (log D_i, log mu_i, log lam_i, ...,\n"
"log noise) by reverse mode (nan where log L is -inf); work and grad None: the value.");

static PyObject *py_celerite(PyObject *self, PyObject *args)
{
    PyObject *ot, *oy, *oD, *omu, *olam, *owork, *ograd;
    double noise;
    buf_t bt = {0}, by = {0}, bD = {0}, bmu = {0}, blam = {0}, bwork = {0}, bgrad = {0};
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "OOOOOdOO", &ot, &oy, &oD, &omu, &olam, &noise, &owork,
                          &ograd))
        return NULL;
    if (take(ot, &bt, 0, sizeof(double), 0, "t") < 0 ||
        take(oD, &bD, 0, sizeof(double), 0, "D") < 0)
        goto done;
    cel_t c;
    c.N = bt.view.len / (Py_ssize_t)sizeof(double);
    c.K = (int)(bD.view.len / (Py_ssize_t)sizeof(double));
    c.J = 2 * c.K;
    if (c.K < 1 || c.J > CEL_JMAX) {
        PyErr_Format(PyExc_ValueError, "celerite_loglike: 1 to %d components, got %d",
                     CEL_JMAX / 2, c.K);
        goto done;
    }
    if (take(oy, &by, c.N, sizeof(double), 0, "y") < 0 ||
        take(omu, &bmu, c.K, sizeof(double), 0, "mu") < 0 ||
        take(olam, &blam, c.K, sizeof(double), 0, "lam") < 0)
        goto done;
    c.t = DBL(bt);
    c.y = DBL(by);
    c.D = DBL(bD);
    c.mu = DBL(bmu);
    c.lam = DBL(blam);
    c.noise = noise;
    c.S = c.V = c.F = c.W = c.d = c.z = NULL;
    int want_grad = ograd != Py_None;
    if (want_grad) {
        Py_ssize_t J = c.J;
        if (take(ograd, &bgrad, 3 * c.K + 1, sizeof(double), 1, "grad") < 0 ||
            take(owork, &bwork, c.N * (J * J + 3 * J + 2), sizeof(double), 1, "work") < 0)
            goto done;
        double *w = DBL(bwork);
        c.S = w;
        c.V = c.S + c.N * J * J;
        c.F = c.V + c.N * J;
        c.W = c.F + c.N * J;
        c.d = c.W + c.N * J;
        c.z = c.d + c.N;
    }
    double ll;
    Py_BEGIN_ALLOW_THREADS
    ll = c.N ? cel_forward(&c) : 0.0;
    if (want_grad) {
        if (isfinite(ll) && c.N)
            cel_reverse(&c, DBL(bgrad));
        else
            for (int j = 0; j < 3 * c.K + 1; j++)
                DBL(bgrad)[j] = NAN;
    }
    Py_END_ALLOW_THREADS
    result = PyFloat_FromDouble(ll);
done:
    release(&bt);
    release(&by);
    release(&bD);
    release(&bmu);
    release(&blam);
    release(&bwork);
    release(&bgrad);
    return result;
}

static PyMethodDef methods[] = {
    {"run", py_run, METH_VARARGS, run_doc},
    {"normals", py_normals, METH_VARARGS, normals_doc},
    {"ziggurat_tables", py_tables, METH_NOARGS, tables_doc},
    {"celerite_loglike", py_celerite, METH_VARARGS, celerite_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernels",
    "Compiled inner loops of the simulations (gyro_nodes.core.kernel) and of the roll "
    "identification's likelihood (gyro_nodes.core.identify).", -1, methods,
};

PyMODINIT_FUNC PyInit__kernels(void)
{
    zig_setup();
    return PyModule_Create(&module);
}
