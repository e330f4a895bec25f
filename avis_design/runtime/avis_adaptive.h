/*
 * avis_adaptive.h -- header-only C99 on-line adaptation for avis_design controller files:
 * FeAF of seed 000 eqs. 22-28 with the NLMS gain law (avis_feaf_*), and FxLMS of seed 004
 * with on-line secondary-path identification from a probe noise, or with a fixed model
 * (avis_fxlms_*, avis_probe_unit / avis_splitmix64 at the end).  Double precision only.
 *
 * Runs the `adaptation` section of a controller file, as rendered into the generated header
 * <PREFIX>.h (macros and tables <PREFIX>_AD_*, see docs/controller_file.md), with the same
 * arithmetic as the Python runtime avis_design.runtime.adaptive.FeAFRuntime (the long sums --
 * filter rows, regressor products -- in a fixed order of our own, not numpy's: results agree
 * to rounding, tests/test_runtime_adaptive.py checks 1e-12; see "Summation order" below):
 *
 *   psi   = Cb xb + Db u;  xb <- Ab xb + Bb u                 basis filters (weak integrators, eq. 17)
 *   y_g   = W_g (psi[basis_g] / scale_g)                      per loop g (scaled weights)
 *   eps   = Ce xe + De e;  xe <- Ae xe + Be e                  S^-1 models (eqs. 24, 28), if e given
 *   eps_g = sign_g eps[outputs_g] + (W_g psi_f(k-1) - H_g(y_g)(k-1))    modified filtered error
 *   W_g[j, i] -= eps_g[j] * (mu_g / (n_j + |psi_f,j|^2)) psi_f(k-1)[i]   NLMS, adapted entries i of row j,
 *                                                                      from sample `warmup` on
 *   psi_f = H_g(psi_s)                                         regressor filter, DF2T biquad
 *
 * Divergence: if an updated weight or an error is not finite, or sum_g |W_g - W_g(0)|_F exceeds
 * divergence_factor * (sum_g |W_g(0)|_F + 1), the update is discarded, adaptation stops
 * (s->adapting = 0, s->diverged_at = k) and avis_feaf_step returns AVIS_DIVERGED; outputs stay
 * finite.  The weights are checked before they are written, so no copy is needed.
 *
 * No allocation and no I/O: the caller passes one work buffer.  The fixed feedforward of the
 * same file (coefficients.state_space: <PREFIX>_A ...) runs with avis_ss_step from
 * avis_runtime.h, included here.
 *
 * Usage (generated header STAGE_FEAF.h), the packed fast path:
 *     avis_feaf_config_t cfg = STAGE_FEAF_AD_CONFIG;
 *     static double work[AVIS_FEAF_PACKED_WORK(STAGE_FEAF)];   (from the header's own macros)
 *     avis_feaf_t s;
 *     if (avis_feaf_init_packed(&s, &cfg, work, sizeof work / sizeof work[0]) != AVIS_OK) ...;
 *     each sample: avis_feaf_step(&s, u, e_or_NULL, y);
 * or, with the smaller buffer of the header's STAGE_FEAF_AD_WORK (avis_feaf_work_size),
 * avis_feaf_init(&s, &cfg, work): the same update, the filters row by row on the tables.
 * FxLMS likewise: avis_fxlms_init_packed with AVIS_FXLMS_PACKED_WORK(P) (fixed model),
 * avis_fxlms_init_ident_packed with AVIS_FXLMS_IDENT_PACKED_WORK(P) (on-line identification;
 * read the model with avis_fxlms_model), or avis_fxlms_init / avis_fxlms_init_ident with
 * <P>_AD_WORK / <P>_AD_IDENT_WORK.
 *
 * Summation order (fixed by this code, not by the compiler or the ISA):
 *   - plain inits (avis_feaf_init, avis_fxlms_init, avis_fxlms_init_ident): dot products in
 *     the 16 partial sums of avis__dot;
 *   - packed inits: every filter row (basis and error filters, W psi of a FeAF loop) a single
 *     accumulator from 0 over its columns in order (avis__pmv, the order of avis_ss_step); the
 *     FeAF deviation norm per output over the basis in order, then over the outputs in order;
 *     V u of the fixed-model FxLMS per row (P0 + V_0 u(k)) + P1, P0 and P1 such serial sums
 *     over the taps [1, h) and [h, n_v) (avis_fxlms__filtered_ref); the identifying FxLMS
 *     (avis_fxlms_init_ident_packed) the plain path's 16 partial sums, those of the modelling
 *     error carried over the actuators (the plain order exactly when n_v is a multiple of 16);
 *     everything else as the plain path.
 *   Both are within n 2^-53 sum |a_j b_j| of the exact sums and agree with the Python runtime
 *   (numpy's order) to rounding.  Reproducibility: built as ISO C (-std=c99 / -std=c11, where
 *   gcc defaults to -ffp-contract=off) or with an explicit -ffp-contract=off, each path gives
 *   the same bits at any -O level, with any AVIS_SOSBANK_LANES (2, 4, 8), with
 *   -DAVIS_NO_VECTOR_EXT and with -march=native (the build matrix of tests/c_builds.py, used by
 *   tests/test_runtime_adaptive_kernels.py and tests/test_runtime_adaptive.py).  GNU C modes or
 *   -ffp-contract=fast contract a*b + c into FMA where the ISA has it: results then differ by
 *   rounding only (bounded as above) and no longer match the probe noise of Python; never
 *   -ffast-math / -Ofast / -fassociative-math (they reorder the sums and assume no NaN / Inf,
 *   on which the divergence checks rely).
 */
#ifndef AVIS_ADAPTIVE_H
#define AVIS_ADAPTIVE_H

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "avis_runtime.h"

#define AVIS_ADAPTIVE_VERSION_MAJOR 1
#define AVIS_ADAPTIVE_VERSION_MINOR 4
#define AVIS_DIVERGED 1
#define AVIS_FEAF_MAX_LOOPS 8


/* ------------------------------------------------------------------------------------------
 * Kernels of the long sums (own code).  A dot product of n terms is summed in 16 partial
 * sums s_0..s_15 (term j into s_(j mod 16): the multiply-adds of one block of 16 terms are
 * independent, so they pipeline and vectorise), combined in the fixed order
 *   p_l = s_l + s_(l+8) (l < 8),  ((p0 + p4) + (p2 + p6)) + ((p1 + p5) + (p3 + p7)),
 * where the n mod 16 trailing terms go first as a block of 8 into s_0..s_7 (if 8 remain),
 * then a block of 4 into s_0..s_3 (if 4 remain), the last 0-3 terms summed in order, added
 * last.  The order is fixed by this code, not by
 * the ISA or the compiler: the GNU-vector paths (2, 4 or 8 lanes) and the plain C99 path (other
 * compilers or -DAVIS_NO_VECTOR_EXT) do the same IEEE operations and give the same bits (no FMA
 * contraction, see avis_runtime.h "Reproducibility").  Against the serial sum the result
 * differs by rounding only: both are within n * 2^-53 * sum_j |a_j b_j| of the exact sum
 * (tests/test_runtime_adaptive_kernels.py checks the bound and the bit equality of the paths).
 * Compared with one serial accumulator this removes the add-latency chain of the long sums
 * (benchmarks/adaptive.py prints the rates against the measured FLOP bound).
 * ------------------------------------------------------------------------------------------ */
#if AVIS_SOSBANK_SIMD
/* vectors of the ISA's width (AVIS_SOSBANK_LANES = 2, 4 or 8 doubles); lane l of vector q
 * holds partial sum q * W + l whatever W is, so every width gives the same bits */
typedef double avis_vd_t_ __attribute__((vector_size(AVIS_SOSBANK_LANES * sizeof(double))));
#define AVIS_DOT_W_ AVIS_SOSBANK_LANES
#endif

/* s[0..15] += the 16-blocks and the trailing 8- and 4-blocks of a . b (n terms); the last
 * n mod 4 terms are added to *t in order */
static inline void avis__dot_acc(double *AVIS_RESTRICT_ s, double *t, const double *AVIS_RESTRICT_ a,
                                 const double *AVIS_RESTRICT_ b, int n)
{
    int j = 0, l;
#if AVIS_SOSBANK_SIMD
    const int W = AVIS_DOT_W_;
    if (n >= 16) {
        avis_vd_t_ s0, s1, s2, s3, s4, s5, s6, s7, x, y;
        AVIS_VLD_(s0, s); AVIS_VLD_(s1, s + W);
        if (W < 8) { AVIS_VLD_(s2, s + 2 * W); AVIS_VLD_(s3, s + 3 * W); }
        if (W < 4) { AVIS_VLD_(s4, s + 4 * W); AVIS_VLD_(s5, s + 5 * W); AVIS_VLD_(s6, s + 6 * W); AVIS_VLD_(s7, s + 7 * W); }
        for (; j + 16 <= n; j += 16) {
            AVIS_VLD_(x, a + j); AVIS_VLD_(y, b + j); s0 += x * y;
            AVIS_VLD_(x, a + j + W); AVIS_VLD_(y, b + j + W); s1 += x * y;
            if (W < 8) {
                AVIS_VLD_(x, a + j + 2 * W); AVIS_VLD_(y, b + j + 2 * W); s2 += x * y;
                AVIS_VLD_(x, a + j + 3 * W); AVIS_VLD_(y, b + j + 3 * W); s3 += x * y;
            }
            if (W < 4) {
                AVIS_VLD_(x, a + j + 4 * W); AVIS_VLD_(y, b + j + 4 * W); s4 += x * y;
                AVIS_VLD_(x, a + j + 5 * W); AVIS_VLD_(y, b + j + 5 * W); s5 += x * y;
                AVIS_VLD_(x, a + j + 6 * W); AVIS_VLD_(y, b + j + 6 * W); s6 += x * y;
                AVIS_VLD_(x, a + j + 7 * W); AVIS_VLD_(y, b + j + 7 * W); s7 += x * y;
            }
        }
        AVIS_VST_(s, s0); AVIS_VST_(s + W, s1);
        if (W < 8) { AVIS_VST_(s + 2 * W, s2); AVIS_VST_(s + 3 * W, s3); }
        if (W < 4) { AVIS_VST_(s + 4 * W, s4); AVIS_VST_(s + 5 * W, s5); AVIS_VST_(s + 6 * W, s6); AVIS_VST_(s + 7 * W, s7); }
    }
    { /* the 8- and 4-blocks below, lane-wise in vectors (the same operations per lane) */
        avis_vd_t_ sv, x, y;
        int q;
        if (j + 8 <= n) {
            for (q = 0; q < 8 / W; ++q) {
                AVIS_VLD_(sv, s + q * W); AVIS_VLD_(x, a + j + q * W); AVIS_VLD_(y, b + j + q * W);
                sv += x * y;
                AVIS_VST_(s + q * W, sv);
            }
            j += 8;
        }
        if (W <= 4 && j + 4 <= n) {
            for (q = 0; q < 4 / W; ++q) {
                AVIS_VLD_(sv, s + q * W); AVIS_VLD_(x, a + j + q * W); AVIS_VLD_(y, b + j + q * W);
                sv += x * y;
                AVIS_VST_(s + q * W, sv);
            }
            j += 4;
        }
    }
#else
    for (; j + 16 <= n; j += 16)
        for (l = 0; l < 16; ++l) s[l] += a[j + l] * b[j + l];
#endif
    if (j + 8 <= n) {
        for (l = 0; l < 8; ++l) s[l] += a[j + l] * b[j + l];
        j += 8;
    }
    if (j + 4 <= n) {
        for (l = 0; l < 4; ++l) s[l] += a[j + l] * b[j + l];
        j += 4;
    }
    for (; j < n; ++j) *t += a[j] * b[j];
}

static inline double avis__dot_sum(const double *s, double t)
{
    return ((((s[0] + s[8]) + (s[4] + s[12])) + ((s[2] + s[10]) + (s[6] + s[14]))) +
            (((s[1] + s[9]) + (s[5] + s[13])) + ((s[3] + s[11]) + (s[7] + s[15])))) + t;
}

static inline double avis__dot(const double *AVIS_RESTRICT_ a, const double *AVIS_RESTRICT_ b, int n)
{
    double s[16] = {0.0}, t = 0.0;
    avis__dot_acc(s, &t, a, b, n);
    return avis__dot_sum(s, t);
}

/* One pass over a row a of the model (n terms) for two dot products sharing it: the operations
 * of avis__dot_acc(se, te, a, x, n) (partial sums carried in se, te) and of avis__dot(a, y, n)
 * (returned), the same bits as those calls.  avis__vpass_upd first applies a pending step to
 * every value just before it is read: a[j] = a[j] + c * (e * xp[j]) (the values of avis__axpy).
 * The 16-blocks run as at most 4 vectors of each sum at a time (with 2 lanes two sweeps over the
 * halves of every block), the partial sums of the returned product combined in registers in
 * avis__dot_sum's order when no trailing terms remain, the trailing terms by avis__dot_acc. */
#if AVIS_SOSBANK_SIMD
/* UPD(o): nothing, or the pending step of the values at a + o (avis__vpass_upd) */
#define AVIS_VPASS_NOUPD_(o)
#define AVIS_VPASS_UPD_(o) AVIS_VLD_(t, xp + (o)); v += c * (e * t); AVIS_VST_(a + (o), v);
#define AVIS_VPASS_Q_(q, eq, gq, UPD)                                                             \
    {                                                                                             \
        const int o_ = b + (q) * W;                                                               \
        AVIS_VLD_(v, a + o_);                                                                     \
        UPD(o_)                                                                                   \
        AVIS_VLD_(t, x + o_); eq += v * t;                                                        \
        AVIS_VLD_(t, y + o_); gq += v * t;                                                        \
    }
#if AVIS_SOSBANK_LANES == 8 /* s_l + s_(l+8) in one vector */
#define AVIS_VPASS_RED_                                                                           \
    if (n % 16 == 0) {                                                                            \
        const avis_vd_t_ p = g0 + g1;                                                             \
        return (((p[0] + p[4]) + (p[2] + p[6])) + ((p[1] + p[5]) + (p[3] + p[7]))) + 0.0;          \
    }
#elif AVIS_SOSBANK_LANES == 4 /* p_0..3 = s_0..3 + s_8..11, p_4..7 = s_4..7 + s_12..15, then p_l + p_(l+4) */
#define AVIS_VPASS_RED_                                                                           \
    if (n % 16 == 0) {                                                                            \
        const avis_vd_t_ q = (g0 + g2) + (g1 + g3);                                               \
        return ((q[0] + q[2]) + (q[1] + q[3])) + 0.0;                                             \
    }
#else
#define AVIS_VPASS_RED_
#endif
#define AVIS_VPASS_SIMD_(UPD)                                                                     \
    if (n >= 16) {                                                                                \
        const int W = AVIS_DOT_W_, NV = 16 / AVIS_DOT_W_ > 4 ? 4 : 16 / AVIS_DOT_W_;              \
        int h, b;                                                                                 \
        for (h = 0; h < 16; h += NV * W) {                                                        \
            avis_vd_t_ e0, e1, e2, e3, g0 = {0}, g1 = {0}, g2 = {0}, g3 = {0}, v, t;              \
            AVIS_VLD_(e0, se + h); AVIS_VLD_(e1, se + h + W);                                     \
            if (NV > 2) { AVIS_VLD_(e2, se + h + 2 * W); AVIS_VLD_(e3, se + h + 3 * W); }         \
            for (b = h; b + 16 - h <= n; b += 16) {                                               \
                AVIS_VPASS_Q_(0, e0, g0, UPD)                                                     \
                AVIS_VPASS_Q_(1, e1, g1, UPD)                                                     \
                if (NV > 2) {                                                                     \
                    AVIS_VPASS_Q_(2, e2, g2, UPD)                                                 \
                    AVIS_VPASS_Q_(3, e3, g3, UPD)                                                 \
                }                                                                                 \
            }                                                                                     \
            AVIS_VST_(se + h, e0); AVIS_VST_(se + h + W, e1);                                     \
            if (NV > 2) { AVIS_VST_(se + h + 2 * W, e2); AVIS_VST_(se + h + 3 * W, e3); }         \
            AVIS_VPASS_RED_                                                                       \
            AVIS_VST_(sg + h, g0); AVIS_VST_(sg + h + W, g1);                                     \
            if (NV > 2) { AVIS_VST_(sg + h + 2 * W, g2); AVIS_VST_(sg + h + 3 * W, g3); }         \
        }                                                                                         \
        j = n - n % 16;                                                                           \
    }
#else
#define AVIS_VPASS_SIMD_(UPD)
#endif

static inline double avis__vpass(double *AVIS_RESTRICT_ se, double *te, const double *AVIS_RESTRICT_ a,
                                 const double *AVIS_RESTRICT_ x, const double *AVIS_RESTRICT_ y, int n)
{
    double sg[16], tg = 0.0; /* written by the vector path (n >= 16), else zeroed here */
    int j = 0, l;
    AVIS_VPASS_SIMD_(AVIS_VPASS_NOUPD_)
    if (j == 0)
        for (l = 0; l < 16; ++l) sg[l] = 0.0;
    avis__dot_acc(se, te, a + j, x + j, n - j);
    avis__dot_acc(sg, &tg, a + j, y + j, n - j);
    return avis__dot_sum(sg, tg);
}

static inline double avis__vpass_upd(double *AVIS_RESTRICT_ a, double c, double e, const double *AVIS_RESTRICT_ xp,
                                     double *AVIS_RESTRICT_ se, double *te, const double *AVIS_RESTRICT_ x,
                                     const double *AVIS_RESTRICT_ y, int n)
{
    double sg[16], tg = 0.0; /* written by the vector path (n >= 16), else zeroed here */
    int j = 0, l;
    AVIS_VPASS_SIMD_(AVIS_VPASS_UPD_)
    if (j == 0)
        for (l = 0; l < 16; ++l) sg[l] = 0.0;
    for (l = j; l < n; ++l) a[l] += c * (e * xp[l]);
    avis__dot_acc(se, te, a + j, x + j, n - j);
    avis__dot_acc(sg, &tg, a + j, y + j, n - j);
    return avis__dot_sum(sg, tg);
}

/* The same for two rows a, a2 of the model sharing x, xp and y (the rows of errors i and i + 1
 * for one actuator, read once for both): the operations of avis__vpass (upd = 0) or
 * avis__vpass_upd (upd = 1: pending steps c (e xp) on a and c (e2 xp) on a2) on each row with
 * its own partial sums (se, te and se2, te2), the same bits; g of the rows into *g1, *g2.
 * Sweeps of 2 vectors of each of the four sums over the 16-blocks. */
#if AVIS_SOSBANK_SIMD
#define AVIS_VPASS2_Q_(q, eq, fq, gq, hq)                                                         \
    {                                                                                             \
        const int o_ = b + (q) * W;                                                               \
        AVIS_VLD_(v, a + o_); AVIS_VLD_(v2, a2 + o_);                                             \
        if (upd) {                                                                                \
            AVIS_VLD_(t, xp + o_);                                                                \
            v += c * (e * t); v2 += c * (e2 * t);                                                 \
            AVIS_VST_(a + o_, v); AVIS_VST_(a2 + o_, v2);                                         \
        }                                                                                         \
        AVIS_VLD_(t, x + o_); eq += v * t; fq += v2 * t;                                          \
        AVIS_VLD_(t, y + o_); gq += v * t; hq += v2 * t;                                          \
    }
#endif
static inline void avis__vpass2(double *AVIS_RESTRICT_ a, double *AVIS_RESTRICT_ a2, int upd, double c, double e,
                                double e2, const double *AVIS_RESTRICT_ xp, double *AVIS_RESTRICT_ se, double *te,
                                double *AVIS_RESTRICT_ se2, double *te2, const double *AVIS_RESTRICT_ x,
                                const double *AVIS_RESTRICT_ y, int n, double *g1, double *g2)
{
    double sg[16], sg2[16], tg = 0.0, tg2 = 0.0;
    int j = 0, l;
#if AVIS_SOSBANK_SIMD
    if (n >= 16) {
        const int W = AVIS_DOT_W_;
        int h, b;
        for (h = 0; h < 16; h += 2 * W) {
            avis_vd_t_ e0, e1, f0, f1, g0 = {0}, g1v = {0}, k0 = {0}, k1 = {0}, v, v2, t;
            AVIS_VLD_(e0, se + h); AVIS_VLD_(e1, se + h + W);
            AVIS_VLD_(f0, se2 + h); AVIS_VLD_(f1, se2 + h + W);
            for (b = h; b + 16 - h <= n; b += 16) {
                AVIS_VPASS2_Q_(0, e0, f0, g0, k0)
                AVIS_VPASS2_Q_(1, e1, f1, g1v, k1)
            }
            AVIS_VST_(se + h, e0); AVIS_VST_(se + h + W, e1);
            AVIS_VST_(se2 + h, f0); AVIS_VST_(se2 + h + W, f1);
#if AVIS_SOSBANK_LANES == 8
            if (n % 16 == 0) {
                const avis_vd_t_ p = g0 + g1v, p2 = k0 + k1;
                *g1 = (((p[0] + p[4]) + (p[2] + p[6])) + ((p[1] + p[5]) + (p[3] + p[7]))) + 0.0;
                *g2 = (((p2[0] + p2[4]) + (p2[2] + p2[6])) + ((p2[1] + p2[5]) + (p2[3] + p2[7]))) + 0.0;
                return;
            }
#endif
            AVIS_VST_(sg + h, g0); AVIS_VST_(sg + h + W, g1v);
            AVIS_VST_(sg2 + h, k0); AVIS_VST_(sg2 + h + W, k1);
        }
        j = n - n % 16;
    }
#endif
    if (j == 0)
        for (l = 0; l < 16; ++l) sg[l] = sg2[l] = 0.0;
    if (upd)
        for (l = j; l < n; ++l) {
            a[l] += c * (e * xp[l]);
            a2[l] += c * (e2 * xp[l]);
        }
    avis__dot_acc(se, te, a + j, x + j, n - j);
    avis__dot_acc(sg, &tg, a + j, y + j, n - j);
    avis__dot_acc(se2, te2, a2 + j, x + j, n - j);
    avis__dot_acc(sg2, &tg2, a2 + j, y + j, n - j);
    *g1 = avis__dot_sum(sg, tg);
    *g2 = avis__dot_sum(sg2, tg2);
}

/* a . b + c . d in one set of partial sums: the terms of c . d are laid out from block 0
 * again (as a dot product of their own) into the same s_0..s_15 and t, one combination */
static inline double avis__dot2(const double *AVIS_RESTRICT_ a, const double *AVIS_RESTRICT_ b, int n,
                                const double *AVIS_RESTRICT_ c, const double *AVIS_RESTRICT_ d, int m)
{
    double s[16] = {0.0}, t = 0.0;
    avis__dot_acc(s, &t, a, b, n);
    avis__dot_acc(s, &t, c, d, m);
    return avis__dot_sum(s, t);
}

/* 1 if every v[j] + c * (e * x[j]) (j < n) is finite, else 0: (z - z) is 0 for a finite z and
 * NaN for an infinite or NaN one, and a NaN survives any sum, so one sum of them (in lanes,
 * no branch per term) decides.  The same values as the commit loop (avis__axpy) computes. */
static inline int avis__axpy_finite(const double *AVIS_RESTRICT_ v, double c, double e,
                                    const double *AVIS_RESTRICT_ x, int n)
{
    double t = 0.0;
    int j = 0;
#if AVIS_SOSBANK_SIMD
    const int W = AVIS_DOT_W_;
    double tl[AVIS_DOT_W_];
    int l;
    avis_vd_t_ acc = {0}, vv, xv, z;
    for (; j + W <= n; j += W) {
        AVIS_VLD_(vv, v + j); AVIS_VLD_(xv, x + j);
        z = vv + c * (e * xv);
        acc += z - z;
    }
    AVIS_VST_(tl, acc);
    for (l = 0; l < W; ++l) t += tl[l];
#endif
    for (; j < n; ++j) {
        const double z = v[j] + c * (e * x[j]);
        t += z - z;
    }
    return t == 0.0;
}

/* max_j |v[j] + c * (e * x[j])| (j < n; the values avis__axpy would write, none written), or NaN
 * if one of them is not finite (the rare exact check of avis_fxlms_init_ident_packed: scalar) */
static inline double avis__axpy_absmax(const double *v, double c, double e, const double *x, int n)
{
    double t = 0.0, mx = 0.0;
    int j;
    for (j = 0; j < n; ++j) {
        const double z = v[j] + c * (e * x[j]);
        t += z - z;
        if (fabs(z) > mx) mx = fabs(z);
    }
    return t == 0.0 ? mx : t; /* t: 0, or NaN */
}

/* v[j] += c * (e * x[j]), j < n (independent terms) */
static inline void avis__axpy(double *AVIS_RESTRICT_ v, double c, double e, const double *AVIS_RESTRICT_ x, int n)
{
    int j = 0;
#if AVIS_SOSBANK_SIMD
    const int W = AVIS_DOT_W_;
    avis_vd_t_ vv, xv;
    for (; j + W <= n; j += W) {
        AVIS_VLD_(vv, v + j); AVIS_VLD_(xv, x + j);
        vv += c * (e * xv);
        AVIS_VST_(v + j, vv);
    }
#endif
    for (; j < n; ++j) v[j] += c * (e * x[j]);
}

/* avis_ss_step with each row's sums done by avis__dot2: y_i = C_i . x + D_i . u, then
 * x <- A x + B u likewise (the filters of the adaptive runtimes, whose matrices stay
 * row-major in the generated tables) */
static inline void avis__ss_step_dot(avis_ss_t *s, const double *u, double *y)
{
    int i;
    const int nx = s->nx, nu = s->nu, ny = s->ny;
    for (i = 0; i < ny; ++i) /* nx = 0: C and x may be NULL, no pointer arithmetic on them */
        y[i] = avis__dot2(nx ? s->C + (long)i * nx : s->D, nx ? s->x : u, nx, s->D + (long)i * nu, u, nu);
    for (i = 0; i < nx; ++i) s->xn[i] = avis__dot2(s->A + (long)i * nx, s->x, nx, s->B + (long)i * nu, u, nu);
    for (i = 0; i < nx; ++i) s->x[i] = s->xn[i];
}

/* ------------------------------------------------------------------------------------------
 * Packed matrix-vector product (own code), the fast path of the packed initialisers
 * (avis_feaf_init_packed, avis_fxlms_init_packed).  A matrix of n rows is copied once, at
 * init, column by column into the caller's work, its rows padded with zero rows to
 * AVIS_PMV_PAD_(n), a multiple of the lane count (the work is sized for AVIS_PMV_ROWS(n), a
 * multiple of 8, so its size does not depend on the ISA).  z = M v then runs column by
 * column: for j = 0, 1, ... in order, z[i] += M[i, j] v[j] for all rows i at once, one SIMD
 * multiply and add per lane block of rows, the row blocks split evenly into chunks of at most
 * 8 vectors (8 independent add chains hide the add latency; no horizontal sums).  Each row
 * is one accumulator that starts
 * at 0 and adds its terms in column order: the serial sum of avis_ss_step / avis_ssp_step,
 * with the same bits in every build (2, 4, 8 lanes, -DAVIS_NO_VECTOR_EXT) without FMA
 * contraction (tests/test_runtime_adaptive_kernels.py checks them against a serial Python
 * loop, bit for bit).
 * ------------------------------------------------------------------------------------------ */
#define AVIS_PMV_ROWS(n) ((((long)(n) + 7L) / 8L) * 8L)
/* the rows actually used: padded to the lane count only (<= AVIS_PMV_ROWS, which sizes the work) */
#if AVIS_SOSBANK_SIMD
#define AVIS_PMV_PAD_(n) ((((long)(n) + AVIS_SOSBANK_LANES - 1L) / AVIS_SOSBANK_LANES) * AVIS_SOSBANK_LANES)
#else
#define AVIS_PMV_PAD_(n) ((long)(n))
#endif

/* pack rows [r0, r0 + n) of row-major A (n x ncol_a, leading dimension lda) into columns
 * [c0, c0 + ncol_a) of packed P (prows padded rows) */
static inline void avis__pack(double *P, long prows, long r0, long c0, const double *A, long n, long ncol_a, long lda)
{
    long i, j;
    for (j = 0; j < ncol_a; ++j)
        for (i = 0; i < n; ++i) P[(c0 + j) * prows + r0 + i] = A[i * lda + j];
}

#if AVIS_SOSBANK_SIMD
/* NV (1..8) vector accumulators over rows r .. r + NV W - 1, unrolled by hand so that they
 * stay in registers at -O2 too */
#define AVIS_PMV_CHUNK_(NV)                                                                       \
    {                                                                                             \
        avis_vd_t_ a0 = {0}, a1 = {0}, a2 = {0}, a3 = {0}, a4 = {0}, a5 = {0}, a6 = {0}, a7 = {0}, m; \
        const double *AVIS_RESTRICT_ col = M + r;                                                 \
        for (j = 0; j < ncol; ++j, col += rows) {                                                 \
            const double vj = v[j];                                                               \
            AVIS_VLD_(m, col); a0 += m * vj;                                                      \
            if (NV > 1) { AVIS_VLD_(m, col + W); a1 += m * vj; }                                  \
            if (NV > 2) { AVIS_VLD_(m, col + 2 * W); a2 += m * vj; }                              \
            if (NV > 3) { AVIS_VLD_(m, col + 3 * W); a3 += m * vj; }                              \
            if (NV > 4) { AVIS_VLD_(m, col + 4 * W); a4 += m * vj; }                              \
            if (NV > 5) { AVIS_VLD_(m, col + 5 * W); a5 += m * vj; }                              \
            if (NV > 6) { AVIS_VLD_(m, col + 6 * W); a6 += m * vj; }                              \
            if (NV > 7) { AVIS_VLD_(m, col + 7 * W); a7 += m * vj; }                              \
        }                                                                                         \
        AVIS_VST_(z + r, a0);                                                                     \
        if (NV > 1) AVIS_VST_(z + r + W, a1);                                                     \
        if (NV > 2) AVIS_VST_(z + r + 2 * W, a2);                                                 \
        if (NV > 3) AVIS_VST_(z + r + 3 * W, a3);                                                 \
        if (NV > 4) AVIS_VST_(z + r + 4 * W, a4);                                                 \
        if (NV > 5) AVIS_VST_(z + r + 5 * W, a5);                                                 \
        if (NV > 6) AVIS_VST_(z + r + 6 * W, a6);                                                 \
        if (NV > 7) AVIS_VST_(z + r + 7 * W, a7);                                                 \
        r += (NV) * W;                                                                            \
    }
#endif

/* z (rows) = M v, M packed (rows = AVIS_PMV_PAD_(n), ncol columns); z must not alias v */
static inline void avis__pmv(const double *AVIS_RESTRICT_ M, long rows, long ncol, const double *AVIS_RESTRICT_ v,
                             double *AVIS_RESTRICT_ z)
{
    long j;
#if AVIS_SOSBANK_SIMD
    const long W = AVIS_DOT_W_, nv = rows / AVIS_DOT_W_, nchunk = (nv + 7) / 8;
    long r = 0, q;
    for (q = 0; q < nchunk; ++q) {
        switch (nv / nchunk + (q < nv % nchunk)) {
        case 8: AVIS_PMV_CHUNK_(8) break;
        case 7: AVIS_PMV_CHUNK_(7) break;
        case 6: AVIS_PMV_CHUNK_(6) break;
        case 5: AVIS_PMV_CHUNK_(5) break;
        case 4: AVIS_PMV_CHUNK_(4) break;
        case 3: AVIS_PMV_CHUNK_(3) break;
        case 2: AVIS_PMV_CHUNK_(2) break;
        default: AVIS_PMV_CHUNK_(1) break;
        }
    }
#else
    long i;
    for (i = 0; i < rows; ++i) z[i] = 0.0;
    for (j = 0; j < ncol; ++j) {
        const double vj = v[j], *col = M + j * rows;
        for (i = 0; i < rows; ++i) z[i] += col[i] * vj;
    }
#endif
}

#if AVIS_SOSBANK_SIMD
/* NV (1..8) vector accumulators of each of two products over rows r .. r + NV W - 1 */
#define AVIS_PMV2_V_(q) { AVIS_VLD_(m, col + (q) * W); a##q += m * va; b##q += m * vb; }
#define AVIS_PMV2_S_(q) { AVIS_VST_(z + r + (q) * W, a##q); AVIS_VST_(y + r + (q) * W, b##q); }
#define AVIS_PMV2_CHUNK_(NV)                                                                      \
    {                                                                                             \
        avis_vd_t_ a0 = {0}, a1 = {0}, a2 = {0}, a3 = {0}, a4 = {0}, a5 = {0}, a6 = {0}, a7 = {0}; \
        avis_vd_t_ b0 = {0}, b1 = {0}, b2 = {0}, b3 = {0}, b4 = {0}, b5 = {0}, b6 = {0}, b7 = {0}, m; \
        const double *AVIS_RESTRICT_ col = M + r;                                                 \
        for (j = 0; j < ncol; ++j, col += rows) {                                                 \
            const double va = v[j], vb = w[j];                                                    \
            AVIS_PMV2_V_(0)                                                                       \
            if (NV > 1) AVIS_PMV2_V_(1)                                                           \
            if (NV > 2) AVIS_PMV2_V_(2)                                                           \
            if (NV > 3) AVIS_PMV2_V_(3)                                                           \
            if (NV > 4) AVIS_PMV2_V_(4)                                                           \
            if (NV > 5) AVIS_PMV2_V_(5)                                                           \
            if (NV > 6) AVIS_PMV2_V_(6)                                                           \
            if (NV > 7) AVIS_PMV2_V_(7)                                                           \
        }                                                                                         \
        AVIS_PMV2_S_(0)                                                                           \
        if (NV > 1) AVIS_PMV2_S_(1)                                                               \
        if (NV > 2) AVIS_PMV2_S_(2)                                                               \
        if (NV > 3) AVIS_PMV2_S_(3)                                                               \
        if (NV > 4) AVIS_PMV2_S_(4)                                                               \
        if (NV > 5) AVIS_PMV2_S_(5)                                                               \
        if (NV > 6) AVIS_PMV2_S_(6)                                                               \
        if (NV > 7) AVIS_PMV2_S_(7)                                                               \
        r += (NV) * W;                                                                            \
    }
#endif

/* z = M v and y = M w in one pass over M (packed as for avis__pmv): each row of each product
 * the serial sum of avis__pmv (the same bits as two avis__pmv calls) */
static inline void avis__pmv2(const double *AVIS_RESTRICT_ M, long rows, long ncol, const double *AVIS_RESTRICT_ v,
                              const double *AVIS_RESTRICT_ w, double *AVIS_RESTRICT_ z, double *AVIS_RESTRICT_ y)
{
    long j;
#if AVIS_SOSBANK_SIMD
    /* 2 NV accumulators: up to 8 vectors per product with the 32 registers of AVX-512, else 4 */
    const long W = AVIS_DOT_W_, nv = rows / AVIS_DOT_W_, cmax = AVIS_DOT_W_ == 8 ? 8 : 4;
    const long nchunk = (nv + cmax - 1) / cmax;
    long r = 0, q;
    for (q = 0; q < nchunk; ++q) {
        switch (nv / nchunk + (q < nv % nchunk)) {
        case 8: AVIS_PMV2_CHUNK_(8) break;
        case 7: AVIS_PMV2_CHUNK_(7) break;
        case 6: AVIS_PMV2_CHUNK_(6) break;
        case 5: AVIS_PMV2_CHUNK_(5) break;
        case 4: AVIS_PMV2_CHUNK_(4) break;
        case 3: AVIS_PMV2_CHUNK_(3) break;
        case 2: AVIS_PMV2_CHUNK_(2) break;
        default: AVIS_PMV2_CHUNK_(1) break;
        }
    }
#else
    long i;
    for (i = 0; i < rows; ++i) z[i] = y[i] = 0.0;
    for (j = 0; j < ncol; ++j) {
        const double vj = v[j], wj = w[j], *col = M + j * rows;
        for (i = 0; i < rows; ++i) {
            z[i] += col[i] * vj;
            y[i] += col[i] * wj;
        }
    }
#endif
}

/* A packed state space: [C D; A B] column-major (rows AVIS_PMV_PAD_(ny + nx), nx + nu
 * columns), v = [x; u], z = [y; x(k+1)] */
typedef struct {
    int nx, nu, ny;
    long rows, ncol;
    double *M, *v, *z;
} avis__pss_t;

/* doubles of work for avis__pss_init (without alignment slack) */
#define AVIS_PSS_WORK_(nx, nu, ny)                                                                \
    (AVIS_PMV_ROWS((long)(nx) + (ny)) * ((long)(nx) + (nu) + 1L) + AVIS_PMV_ROWS((long)(nx) + (nu)))

static inline double *avis__pss_init(avis__pss_t *s, int nx, int nu, int ny, const double *A, const double *B,
                                     const double *C, const double *D, double *p)
{
    s->nx = nx; s->nu = nu; s->ny = ny;
    s->rows = AVIS_PMV_PAD_((long)nx + ny);
    s->ncol = (long)nx + nu;
    s->M = p; p += s->rows * s->ncol;
    s->z = p; p += s->rows;
    s->v = p; p += AVIS_PMV_ROWS(s->ncol);
    memset(s->M, 0, (size_t)(s->rows * s->ncol) * sizeof(double));
    if (nx) {
        avis__pack(s->M, s->rows, 0, 0, C, ny, nx, nx);
        avis__pack(s->M, s->rows, ny, 0, A, nx, nx, nx);
        avis__pack(s->M, s->rows, ny, nx, B, nx, nu, nu);
    }
    avis__pack(s->M, s->rows, 0, nx, D, ny, nu, nu);
    return p;
}

static inline void avis__pss_reset(avis__pss_t *s)
{
    memset(s->v, 0, (size_t)s->ncol * sizeof(double));
    memset(s->z, 0, (size_t)s->rows * sizeof(double));
}

/* z = [y; x(k+1)] for input u (y = z[0..ny-1] until the next step), x <- x(k+1) */
static inline const double *avis__pss_step(avis__pss_t *s, const double *u)
{
    int i;
    double *v = s->v;
    const double *zx = s->z + s->ny;
    for (i = 0; i < s->nu; ++i) v[s->nx + i] = u[i];
    avis__pmv(s->M, s->rows, s->ncol, s->v, s->z);
    memcpy(v, zx, (size_t)s->nx * sizeof(double));
    return s->z;
}

typedef struct {
    int nu, ny, ne, nb;          /* controller inputs, outputs, error inputs, basis functions */
    int nxb, nxe;                /* states of the basis and error filters */
    const double *Ab, *Bb, *Cb, *Db, *Ae, *Be, *Ce, *De; /* row-major */
    int nloops, warmup, modified;
    double divergence_factor;
    const int *loop_nout, *loop_nbasis; /* nloops each */
    const int *loop_outputs;     /* concatenated over loops: sum nout */
    const int *loop_basis;       /* concatenated: sum nbasis */
    const double *loop_scale;    /* concatenated: sum nbasis */
    const double *loop_w0;       /* concatenated, row-major per loop: sum nout*nbasis (physical units) */
    const unsigned char *loop_mask; /* same layout as loop_w0: 1 = adapted */
    const double *loop_sign, *loop_mu; /* nloops each */
    const double *loop_hb, *loop_ha;   /* 3 per loop: regressor filter b0 b1 b2, 1 a1 a2 */
} avis_feaf_config_t;

typedef struct {
    avis_feaf_config_t c;
    avis_ss_t basis, err;
    int no, nbt, nw;             /* sum nout, sum nbasis, sum nout*nbasis */
    double *psi, *eps_raw, *psi_s, *pf, *pz1, *pz2, *hz1, *hz2, *hu, *eps, *gain, *W, *W0;
    double bound;
    long k;
    int adapting;
    long diverged_at;            /* -1 while healthy */
    int packed;                  /* 1: avis_feaf_init_packed (the layout below), 0: avis_feaf_init */
    avis__pss_t pb, pe;          /* packed: the basis and error filters */
    long lrows[AVIS_FEAF_MAX_LOOPS]; /* packed: outputs of loop g padded to the lane count */
    int lfull[AVIS_FEAF_MAX_LOOPS];  /* packed: 1 if every weight of loop g is adapted */
    /* packed: per loop, column-major (basis i, output j at i * lrows[g] + j): the weights WT,
     * their initial values W0T, the prospective weights WnT, the mask MK (1.0 / 0.0); per loop
     * lrows[g] values: outputs yv, modified-error products mev, errors ev, gains gv, and the
     * number of adapted weights of each output nn */
    double *WT, *W0T, *WnT, *MK, *yv, *mev, *ev, *gv, *nn;
} avis_feaf_t;

static inline long avis_feaf_work_size(const avis_feaf_config_t *c)
{
    long no = 0, nbt = 0, nw = 0;
    int g;
    for (g = 0; g < c->nloops; ++g) {
        no += c->loop_nout[g];
        nbt += c->loop_nbasis[g];
        nw += (long)c->loop_nout[g] * c->loop_nbasis[g];
    }
    return 2L * c->nxb + 2L * c->nxe + c->nb + c->ny + 4L * nbt + 5L * no + 2L * nw;
}

/* Doubles of work avis_feaf_init_packed needs on top of avis_feaf_work_size: the basis and
 * error filters packed (AVIS_PSS_WORK_ each), per loop 4 packed matrices of
 * AVIS_PMV_ROWS(nout) x nbasis and 5 vectors of AVIS_PMV_ROWS(nout), and 8 of slack for the
 * 64-byte alignment.  AVIS_FEAF_PACKED_WORK(P) bounds it from the macros of a generated
 * header <P>.h alone (loops drive distinct outputs from distinct basis functions, as the
 * controller file validator requires: sum AVIS_PMV_ROWS(nout) <= ny + 7 nloops, nbasis <= nb):
 *     static double work[AVIS_FEAF_PACKED_WORK(P)];
 *     avis_feaf_init_packed(&s, &cfg, work, sizeof work / sizeof work[0]);
 * avis_feaf_packed_work_size(&cfg) is the exact need (init refuses less). */
#define AVIS_FEAF_PACKED_EXTRA(nxb, nu, nb, nxe, ne, ny, nw, nloops)                              \
    (AVIS_PSS_WORK_(nxb, nu, nb) + AVIS_PSS_WORK_(nxe, ne, ny) +                                  \
     4L * ((long)(nw) + 7L * (long)(nloops) * (long)(nb)) + 5L * ((long)(ny) + 7L * (long)(nloops)) + 8L)
#define AVIS_FEAF_PACKED_WORK(P)                                                                  \
    (P##_AD_WORK + AVIS_FEAF_PACKED_EXTRA(P##_AD_NXB, P##_NU, P##_AD_NB, P##_AD_NXE, P##_AD_NE, P##_NY, \
                                          P##_AD_NW, P##_AD_NLOOPS))

static inline long avis_feaf_packed_work_size(const avis_feaf_config_t *c)
{
    long pm = 0, pv = 0;
    int g;
    for (g = 0; g < c->nloops; ++g) {
        pm += AVIS_PMV_ROWS(c->loop_nout[g]) * c->loop_nbasis[g];
        pv += AVIS_PMV_ROWS(c->loop_nout[g]);
    }
    return avis_feaf_work_size(c) + AVIS_PSS_WORK_(c->nxb, c->nu, c->nb) + AVIS_PSS_WORK_(c->nxe, c->ne, c->ny) +
           4L * pm + 5L * pv + 8L;
}

static inline void avis_feaf_reset(avis_feaf_t *s)
{
    const avis_feaf_config_t *c = &s->c;
    int g, i, j, ob = 0, ow = 0;
    double sum = 0.0;
    avis_ss_reset(&s->basis);
    avis_ss_reset(&s->err);
    if (s->packed) {
        avis__pss_reset(&s->pb);
        avis__pss_reset(&s->pe);
    }
    for (i = 0; i < s->nbt; ++i) s->pf[i] = s->pz1[i] = s->pz2[i] = 0.0;
    for (i = 0; i < s->no; ++i) s->hz1[i] = s->hz2[i] = s->hu[i] = 0.0;
    for (g = 0; g < c->nloops; ++g) {
        const int no = c->loop_nout[g], nb = c->loop_nbasis[g];
        double ss = 0.0;
        for (j = 0; j < no; ++j)
            for (i = 0; i < nb; ++i) {
                const double w = c->loop_w0[ow + j * nb + i] * c->loop_scale[ob + i];
                s->W[ow + j * nb + i] = s->W0[ow + j * nb + i] = w;
                ss += w * w;
            }
        sum += sqrt(ss);
        ob += nb;
        ow += no * nb;
    }
    if (s->packed) { /* the weights transposed, outputs padded with zero rows */
        long pw = 0;
        for (g = 0, ob = 0, ow = 0; g < c->nloops; ++g) {
            const int no = c->loop_nout[g], nb = c->loop_nbasis[g];
            const long R = s->lrows[g];
            for (i = 0; i < nb; ++i)
                for (j = 0; j < R; ++j)
                    s->WT[pw + i * R + j] = s->W0T[pw + i * R + j] = j < no ? s->W[ow + j * nb + i] : 0.0;
            ob += nb;
            ow += no * nb;
            pw += R * nb;
        }
    }
    s->bound = c->divergence_factor * (sum + 1.0);
    s->k = 0;
    s->adapting = 1;
    s->diverged_at = -1;
}

static inline int avis_feaf__init(avis_feaf_t *s, const avis_feaf_config_t *c, double *work, long nwork, int packed)
{
    int g, i;
    double *p = work;
    if (!s || !c || !work || c->nloops < 1 || c->nloops > AVIS_FEAF_MAX_LOOPS || c->nb < 1 || c->ne < 1 ||
        c->nu < 1 || c->ny < 1 || c->nxb < 0 || c->nxe < 0)
        return AVIS_EINVAL;
    if (packed && nwork < avis_feaf_packed_work_size(c)) return AVIS_EINVAL;
    memset(s, 0, sizeof *s);
    s->c = *c;
    s->no = s->nbt = s->nw = 0;
    for (g = 0; g < c->nloops; ++g) {
        if (c->loop_nout[g] < 1 || c->loop_nbasis[g] < 1 || c->loop_ha[3 * g] != 1.0) return AVIS_EINVAL;
        s->no += c->loop_nout[g];
        s->nbt += c->loop_nbasis[g];
        s->nw += c->loop_nout[g] * c->loop_nbasis[g];
    }
    for (i = 0; i < s->no; ++i)
        if (c->loop_outputs[i] < 0 || c->loop_outputs[i] >= c->ny) return AVIS_EINVAL;
    for (i = 0; i < s->nbt; ++i)
        if (c->loop_basis[i] < 0 || c->loop_basis[i] >= c->nb || !(c->loop_scale[i] > 0.0)) return AVIS_EINVAL;
    if (avis_ss_init(&s->basis, c->nxb, c->nu, c->nb, c->Ab, c->Bb, c->Cb, c->Db, c->nxb ? p : NULL) != AVIS_OK)
        return AVIS_EINVAL;
    p += 2 * c->nxb;
    if (avis_ss_init(&s->err, c->nxe, c->ne, c->ny, c->Ae, c->Be, c->Ce, c->De, c->nxe ? p : NULL) != AVIS_OK)
        return AVIS_EINVAL;
    p += 2 * c->nxe;
    s->psi = p; p += c->nb;
    s->eps_raw = p; p += c->ny;
    s->psi_s = p; p += s->nbt;
    s->pf = p; p += s->nbt;
    s->pz1 = p; p += s->nbt;
    s->pz2 = p; p += s->nbt;
    s->hz1 = p; p += s->no;
    s->hz2 = p; p += s->no;
    s->hu = p; p += s->no;
    s->eps = p; p += s->no;
    s->gain = p; p += s->no;
    s->W = p; p += s->nw;
    s->W0 = p; p += s->nw;
    s->packed = packed;
    if (packed) { /* 64-byte aligned packed matrices (8 doubles of slack in the size) */
        const uintptr_t mis = (uintptr_t)p % 64u;
        long pm = 0, pv = 0, l;
        if (mis % sizeof(double) == 0 && mis) p += (64u - mis) / sizeof(double);
        p = avis__pss_init(&s->pb, c->nxb, c->nu, c->nb, c->Ab, c->Bb, c->Cb, c->Db, p);
        p = avis__pss_init(&s->pe, c->nxe, c->ne, c->ny, c->Ae, c->Be, c->Ce, c->De, p);
        for (g = 0; g < c->nloops; ++g) {
            s->lrows[g] = AVIS_PMV_PAD_(c->loop_nout[g]);
            pm += s->lrows[g] * c->loop_nbasis[g];
            pv += s->lrows[g];
        }
        s->WT = p; p += pm;
        s->W0T = p; p += pm;
        s->WnT = p; p += pm;
        s->MK = p; p += pm;
        s->yv = p; p += pv;
        s->mev = p; p += pv;
        s->ev = p; p += pv;
        s->gv = p; p += pv;
        s->nn = p;
        for (l = 0; l < 5 * pv; ++l) s->yv[l] = 0.0; /* padding entries stay 0 */
        for (g = 0, pm = 0, pv = 0, l = 0; g < c->nloops; ++g) {
            const int no = c->loop_nout[g], nb = c->loop_nbasis[g];
            const long R = s->lrows[g];
            int n = 0;
            for (i = 0; i < nb; ++i) {
                int j;
                for (j = 0; j < R; ++j) {
                    const int m = j < no && c->loop_mask[l + j * nb + i];
                    s->MK[pm + i * R + j] = m ? 1.0 : 0.0;
                    s->nn[pv + j] += m;
                    n += m;
                }
            }
            s->lfull[g] = n == no * nb;
            pm += R * nb;
            pv += R;
            l += (long)no * nb;
        }
    }
    avis_feaf_reset(s);
    return AVIS_OK;
}

/* work: avis_feaf_work_size(c) doubles (<P>_AD_WORK); the filters run row by row on the
 * tables (the 16-lane sums of avis__dot) */
static inline int avis_feaf_init(avis_feaf_t *s, const avis_feaf_config_t *c, double *work)
{
    return avis_feaf__init(s, c, work, 0, 0);
}

/* The fast path: work of nwork >= avis_feaf_packed_work_size(c) doubles (AVIS_FEAF_PACKED_WORK(P)),
 * the basis and error filters packed into it (avis__pmv: serial row sums, the order of
 * avis_ss_step), the rest as avis_feaf_init.  EINVAL also for a too small nwork. */
static inline int avis_feaf_init_packed(avis_feaf_t *s, const avis_feaf_config_t *c, double *work, long nwork)
{
    return avis_feaf__init(s, c, work, nwork, 1);
}

/* the per-loop regressor filters H_g (second order, direct form II transposed) of both steps:
 * psi_f(k) from psi_s(k), for the update at k + 1 */
static inline void avis_feaf__regressor_filters(avis_feaf_t *s)
{
    const avis_feaf_config_t *c = &s->c;
    int g, i, ob;
    for (g = 0, ob = 0; g < c->nloops; ++g) {
        const int nb = c->loop_nbasis[g];
        const double *hb = c->loop_hb + 3 * g, *ha = c->loop_ha + 3 * g;
        for (i = 0; i < nb; ++i) {
            const double x = s->psi_s[ob + i];
            const double yf = s->pz1[ob + i] + hb[0] * x;
            s->pz1[ob + i] = s->pz2[ob + i] + x * hb[1] - yf * ha[1];
            s->pz2[ob + i] = x * hb[2] - yf * ha[2];
            s->pf[ob + i] = yf;
        }
        ob += nb;
    }
}

/* the step of avis_feaf_init: weights row-major, filters row by row (avis__dot2) */
static inline int avis_feaf__step_rows(avis_feaf_t *s, const double *u, const double *e, double *y)
{
    const avis_feaf_config_t *c = &s->c;
    int g, i, j, ob, oo, ow, rc = AVIS_OK;
    const long k = s->k;
    const int update = e && s->adapting && k >= c->warmup && k >= 1;
    double dev = 0.0;
    int finite = 1;
    const double *psi = s->psi, *eps_raw = s->eps_raw;
    avis__ss_step_dot(&s->basis, u, s->psi);
    for (i = 0; i < c->ny; ++i) y[i] = 0.0;
    for (g = 0, ob = 0, oo = 0, ow = 0; g < c->nloops; ++g) {
        const int no = c->loop_nout[g], nb = c->loop_nbasis[g];
        for (i = 0; i < nb; ++i) s->psi_s[ob + i] = psi[c->loop_basis[ob + i]] / c->loop_scale[ob + i];
        for (j = 0; j < no; ++j) {
            double acc = 0.0;
            for (i = 0; i < nb; ++i) acc += s->W[ow + j * nb + i] * s->psi_s[ob + i];
            y[c->loop_outputs[oo + j]] = acc;
        }
        ob += nb; oo += no; ow += no * nb;
    }
    if (e) avis__ss_step_dot(&s->err, e, s->eps_raw);
    for (g = 0, ob = 0, oo = 0, ow = 0; g < c->nloops; ++g) {
        const int no = c->loop_nout[g], nb = c->loop_nbasis[g];
        const double *hb = c->loop_hb + 3 * g, *ha = c->loop_ha + 3 * g;
        for (j = 0; j < no; ++j) {
            const double yg = y[c->loop_outputs[oo + j]];
            double hy;
            if (e) {
                double ej = c->loop_sign[g] * eps_raw[c->loop_outputs[oo + j]];
                if (c->modified && k) {
                    double acc = 0.0;
                    for (i = 0; i < nb; ++i) acc += s->W[ow + j * nb + i] * s->pf[ob + i];
                    ej = ej + (acc - s->hu[oo + j]);
                }
                s->eps[oo + j] = ej;
                if (!isfinite(ej)) finite = 0;
            }
            hy = hb[0] * yg + s->hz1[oo + j];
            s->hz1[oo + j] = hb[1] * yg - ha[1] * hy + s->hz2[oo + j];
            s->hz2[oo + j] = hb[2] * yg - ha[2] * hy;
            s->hu[oo + j] = hy;
        }
        if (update) { /* pass 1: prospective weights, checked before anything is written */
            double ss = 0.0;
            for (j = 0; j < no; ++j) {
                const unsigned char *m = c->loop_mask + ow + j * nb;
                double pw = 0.0;
                int n = 0;
                for (i = 0; i < nb; ++i)
                    if (m[i]) { pw += s->pf[ob + i] * s->pf[ob + i]; ++n; }
                s->gain[oo + j] = n ? c->loop_mu[g] / ((double)n + pw) : 0.0;
                for (i = 0; i < nb; ++i) {
                    const double w = s->W[ow + j * nb + i];
                    const double wn = m[i] ? w - s->eps[oo + j] * (s->gain[oo + j] * s->pf[ob + i]) : w;
                    const double d = wn - s->W0[ow + j * nb + i];
                    if (!isfinite(wn)) finite = 0;
                    ss += d * d;
                }
            }
            dev += sqrt(ss);
        }
        ob += nb; oo += no; ow += no * nb;
    }
    if (update) {
        if (!finite || !(dev <= s->bound)) {
            s->adapting = 0;
            s->diverged_at = k;
            rc = AVIS_DIVERGED;
        } else { /* pass 2: commit */
            for (g = 0, ob = 0, oo = 0, ow = 0; g < c->nloops; ++g) {
                const int no = c->loop_nout[g], nb = c->loop_nbasis[g];
                for (j = 0; j < no; ++j) {
                    const unsigned char *m = c->loop_mask + ow + j * nb;
                    for (i = 0; i < nb; ++i)
                        if (m[i]) s->W[ow + j * nb + i] -= s->eps[oo + j] * (s->gain[oo + j] * s->pf[ob + i]);
                }
                ob += nb; oo += no; ow += no * nb;
            }
        }
    }
    avis_feaf__regressor_filters(s); /* psi_f(k) for the update at k + 1 */
    s->k = k + 1;
    return rc;
}

#if AVIS_SOSBANK_SIMD
typedef long long avis_vi_t_ __attribute__((vector_size(AVIS_SOSBANK_LANES * sizeof(long long))));
/* ss += v[0], v[1], ..., v[nl - 1] in this order (nl <= lanes), from the register */
#if AVIS_SOSBANK_LANES == 8
#define AVIS_HSUM_ORDERED_(ss, v, nl)                                                             \
    {                                                                                             \
        ss += v[0];                                                                               \
        if (nl > 1) ss += v[1];                                                                   \
        if (nl > 2) ss += v[2];                                                                   \
        if (nl > 3) ss += v[3];                                                                   \
        if (nl > 4) ss += v[4];                                                                   \
        if (nl > 5) ss += v[5];                                                                   \
        if (nl > 6) ss += v[6];                                                                   \
        if (nl > 7) ss += v[7];                                                                   \
    }
#elif AVIS_SOSBANK_LANES == 4
#define AVIS_HSUM_ORDERED_(ss, v, nl)                                                             \
    {                                                                                             \
        ss += v[0];                                                                               \
        if (nl > 1) ss += v[1];                                                                   \
        if (nl > 2) ss += v[2];                                                                   \
        if (nl > 3) ss += v[3];                                                                   \
    }
#else
#define AVIS_HSUM_ORDERED_(ss, v, nl)                                                             \
    {                                                                                             \
        ss += v[0];                                                                               \
        if (nl > 1) ss += v[1];                                                                   \
    }
#endif
#endif

/* Prospective NLMS weights of one packed loop (R padded outputs, no of them used, nb basis
 * functions):
 *   WnT[i, j] = MK[i, j] ? WT[i, j] - ev[j] * (gv[j] * pf[i]) : WT[i, j]
 * (the operations of avis_feaf__step_rows, exactly); returns sum_j (sum_i (WnT - W0T)^2) with
 * each output's sum over i in order, then the outputs in order (padding rows, all 0, left out:
 * adding +0 to the non-negative sum changes nothing), and adds WnT - WnT (0, or NaN for a
 * non-finite weight) of every weight to *bad. */
static inline double avis_feaf__prospect(const double *AVIS_RESTRICT_ WT, const double *AVIS_RESTRICT_ W0T,
                                         double *AVIS_RESTRICT_ WnT, const double *AVIS_RESTRICT_ MK, long R, int no,
                                         int nb, const double *AVIS_RESTRICT_ pf, const double *AVIS_RESTRICT_ ev,
                                         const double *AVIS_RESTRICT_ gv, double *bad)
{
    double ss = 0.0, b = 0.0;
    long i, j;
#if AVIS_SOSBANK_SIMD
    const long W = AVIS_DOT_W_;
    avis_vd_t_ bd = {0};
    for (j = 0; j < R; j += W) {
        const long nl = no - j < W ? no - j : W;
        avis_vd_t_ ej, gj, acc = {0}, zero = {0}, w, w0, mk, wn, d;
        AVIS_VLD_(ej, ev + j);
        AVIS_VLD_(gj, gv + j);
        for (i = 0; i < nb; ++i) {
            const long o = i * R + j;
            avis_vi_t_ sel;
            AVIS_VLD_(w, WT + o); AVIS_VLD_(w0, W0T + o); AVIS_VLD_(mk, MK + o);
            wn = w - ej * (gj * pf[i]);
            sel = (avis_vi_t_)(mk != zero);
            wn = (avis_vd_t_)(((avis_vi_t_)wn & sel) | ((avis_vi_t_)w & ~sel));
            AVIS_VST_(WnT + o, wn);
            bd += wn - wn;
            d = wn - w0;
            acc += d * d;
        }
        AVIS_HSUM_ORDERED_(ss, acc, nl)
    }
    AVIS_HSUM_ORDERED_(b, bd, W) /* 0, or NaN */
#else
    (void)no; /* every row (the padding rows add 0) */
    for (j = 0; j < R; ++j) {
        double acc = 0.0;
        for (i = 0; i < nb; ++i) {
            const long o = i * R + j;
            const double w = WT[o], wn = MK[o] != 0.0 ? w - ev[j] * (gv[j] * pf[i]) : w, d = wn - W0T[o];
            WnT[o] = wn;
            b += wn - wn;
            acc += d * d;
        }
        ss += acc;
    }
#endif
    *bad += b;
    return ss;
}

/* yv = WT^T psi_s and, if mev, mev = WT^T pf (W psi_s and W psi_f of one packed loop): each
 * row summed serially over the basis functions, the sums of avis__pmv, both in one pass */
static inline void avis_feaf__outputs(const double *AVIS_RESTRICT_ WT, long R, int nb, const double *AVIS_RESTRICT_ ps,
                                      const double *AVIS_RESTRICT_ pf, double *AVIS_RESTRICT_ yv,
                                      double *AVIS_RESTRICT_ mev)
{
#if AVIS_SOSBANK_SIMD
    const long W = AVIS_DOT_W_;
    long i, j;
    if (!mev || R > 2 * W) {
        avis__pmv(WT, R, nb, ps, yv);
        if (mev) avis__pmv(WT, R, nb, pf, mev);
        return;
    }
    for (j = 0; j < R; j += W) { /* 1 or 2 row blocks: 2 or 4 independent chains */
        avis_vd_t_ y0 = {0}, m0 = {0}, y1 = {0}, m1 = {0}, w;
        const int two = j + 2 * W <= R;
        for (i = 0; i < nb; ++i) {
            AVIS_VLD_(w, WT + i * R + j); y0 += w * ps[i]; m0 += w * pf[i];
            if (two) { AVIS_VLD_(w, WT + i * R + j + W); y1 += w * ps[i]; m1 += w * pf[i]; }
        }
        AVIS_VST_(yv + j, y0); AVIS_VST_(mev + j, m0);
        if (two) { AVIS_VST_(yv + j + W, y1); AVIS_VST_(mev + j + W, m1); j += W; }
    }
#else
    avis__pmv(WT, R, nb, ps, yv);
    if (mev) avis__pmv(WT, R, nb, pf, mev);
#endif
}

/* gains of a loop with a partial mask: gv[j] = n_j ? mu / (n_j + pw_j) : 0, pw_j the sum over the
 * adapted i of pf_i^2 in order (a term of a weight not adapted adds +0.0 to the non-negative
 * sum: the same value as skipping it), n_j = nn[j] the number of adapted weights of row j; the
 * divisions for the no used rows only (a padding row has no adapted weight: its pw_j is 0) */
static inline void avis_feaf__gains(const double *AVIS_RESTRICT_ MK, const double *AVIS_RESTRICT_ nn, long R, int no,
                                    int nb, const double *AVIS_RESTRICT_ pf, double mu, double *AVIS_RESTRICT_ gv)
{
    long i, j;
#if AVIS_SOSBANK_SIMD
    const long W = AVIS_DOT_W_;
    for (j = 0; j < R; j += W) {
        avis_vd_t_ pw = {0}, zero = {0}, mk, t;
        for (i = 0; i < nb; ++i) {
            AVIS_VLD_(mk, MK + i * R + j);
            t = zero + pf[i] * pf[i];
            pw += (avis_vd_t_)((avis_vi_t_)t & (avis_vi_t_)(mk != zero));
        }
        AVIS_VST_(gv + j, pw);
    }
#else
    for (j = 0; j < R; ++j) gv[j] = 0.0;
    for (i = 0; i < nb; ++i) {
        const double t = pf[i] * pf[i];
        for (j = 0; j < R; ++j) gv[j] += MK[i * R + j] != 0.0 ? t : 0.0;
    }
#endif
    for (j = 0; j < no; ++j) gv[j] = nn[j] != 0.0 ? mu / (nn[j] + gv[j]) : 0.0; /* padding rows keep 0 */
}

/* the step of avis_feaf_init_packed: filters and loops packed (avis__pmv, avis_feaf__prospect);
 * the same operations as avis_feaf__step_rows except the order of the filter sums (serial)
 * and of the deviation sum (per output, then over the outputs) */
static inline int avis_feaf__step_packed(avis_feaf_t *s, const double *u, const double *e, double *y)
{
    const avis_feaf_config_t *c = &s->c;
    int g, i, j, ob, oo, rc = AVIS_OK;
    long pm, pv;
    const long k = s->k;
    const int update = e && s->adapting && k >= c->warmup && k >= 1;
    double dev = 0.0, bad = 0.0;
    int finite = 1;
    const double *psi = avis__pss_step(&s->pb, u), *eps_raw = e ? avis__pss_step(&s->pe, e) : NULL;
    for (i = 0; i < c->ny; ++i) y[i] = 0.0;
    for (i = 0; i < s->nbt; ++i) s->psi_s[i] = psi[c->loop_basis[i]] / c->loop_scale[i]; /* every loop */
    for (g = 0, ob = 0, oo = 0, pm = 0, pv = 0; g < c->nloops; ++g) {
        const int no = c->loop_nout[g], nb = c->loop_nbasis[g];
        const long R = s->lrows[g];
        const double *hb = c->loop_hb + 3 * g, *ha = c->loop_ha + 3 * g;
        const double *WT = s->WT + pm, *pf = s->pf + ob;
        double *yv = s->yv + pv, *mev = s->mev + pv, *ev = s->ev + pv, *gv = s->gv + pv;
        avis_feaf__outputs(WT, R, nb, s->psi_s + ob, pf, yv, e && c->modified && k ? mev : NULL);
        for (j = 0; j < no; ++j) {
            const double yg = yv[j];
            double hy;
            y[c->loop_outputs[oo + j]] = yg;
            if (e) {
                double ej = c->loop_sign[g] * eps_raw[c->loop_outputs[oo + j]];
                if (c->modified && k) ej = ej + (mev[j] - s->hu[oo + j]);
                ev[j] = ej;
                if (!isfinite(ej)) finite = 0;
            }
            hy = hb[0] * yg + s->hz1[oo + j];
            s->hz1[oo + j] = hb[1] * yg - ha[1] * hy + s->hz2[oo + j];
            s->hz2[oo + j] = hb[2] * yg - ha[2] * hy;
            s->hu[oo + j] = hy;
        }
        if (update) { /* gains, then the prospective weights (checked before anything is written) */
            if (s->lfull[g]) { /* every row: all nb basis functions, the same power */
                double pw = 0.0;
                for (i = 0; i < nb; ++i) pw += pf[i] * pf[i];
                for (j = 0; j < no; ++j) gv[j] = c->loop_mu[g] / ((double)nb + pw);
            } else {
                avis_feaf__gains(s->MK + pm, s->nn + pv, R, no, nb, pf, c->loop_mu[g], gv);
            }
            dev += sqrt(avis_feaf__prospect(WT, s->W0T + pm, s->WnT + pm, s->MK + pm, R, no, nb, pf, ev, gv, &bad));
        }
        ob += nb; oo += no; pm += R * nb; pv += R;
    }
    if (update) {
        if (!finite || bad != 0.0 || !(dev <= s->bound)) {
            s->adapting = 0;
            s->diverged_at = k;
            rc = AVIS_DIVERGED;
        } else { /* commit */
            memcpy(s->WT, s->WnT, (size_t)pm * sizeof(double));
        }
    }
    avis_feaf__regressor_filters(s); /* psi_f(k) for the update at k + 1 */
    s->k = k + 1;
    return rc;
}

/* One sample: u (nu) -> y (ny); e (ne) or NULL (no update).  Returns AVIS_OK or, on the sample
 * where divergence is detected, AVIS_DIVERGED (the update is discarded, adaptation stops). */
static inline int avis_feaf_step(avis_feaf_t *s, const double *u, const double *e, double *y)
{
    return s->packed ? avis_feaf__step_packed(s, u, e, y) : avis_feaf__step_rows(s, u, e, y);
}

/* Current weights of loop g in physical units (nout x nbasis, row-major) into out. */
static inline void avis_feaf_weights(const avis_feaf_t *s, int g, double *out)
{
    const avis_feaf_config_t *c = &s->c;
    int h, i, j, ob = 0, ow = 0;
    long pm = 0;
    for (h = 0; h < g; ++h) {
        ob += c->loop_nbasis[h];
        ow += c->loop_nout[h] * c->loop_nbasis[h];
        if (s->packed) pm += s->lrows[h] * c->loop_nbasis[h];
    }
    for (j = 0; j < c->loop_nout[g]; ++j)
        for (i = 0; i < c->loop_nbasis[g]; ++i)
            out[j * c->loop_nbasis[g] + i] =
                (s->packed ? s->WT[pm + i * s->lrows[g] + j] : s->W[ow + j * c->loop_nbasis[g] + i]) /
                c->loop_scale[ob + i];
}

/* ------------------------------------------------------------------------------------------
 * Probe noise of the FxLMS secondary-path identification (avis_design/adaptive/probe_noise.py
 * specifies it; both produce the same integers and the same doubles):
 *   SplitMix64: state += 0x9E3779B97F4A7C15; z = state; z = (z ^ z >> 30) * 0xBF58476D1CE4E5B9;
 *               z = (z ^ z >> 27) * 0x94D049BB133111EB; output z ^ z >> 31      (mod 2^64)
 *   unit value: c_j = ((x_j >> 12) + 0.5) 2^-52 - 0.5 from four outputs (exact), then
 *               z = (((c_0 + c_1) + c_2) + c_3) * sqrt(3): mean 0, variance 1 (Irwin-Hall n = 4).
 * Only IEEE adds and multiplies: identical to numpy as long as the compiler does not contract
 * them into FMAs (-std=c99 keeps -ffp-contract=off; do not build this with -ffp-contract=fast).
 * A user seed s is the initial state (probe_noise.seed_state); the controller file stores the
 * position reached (probe_state), which is what avis_fxlms_ident_config_t.probe_state takes.
 * ------------------------------------------------------------------------------------------ */
static inline uint64_t avis_splitmix64_mix(uint64_t z)
{
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

static inline uint64_t avis_splitmix64(uint64_t *state)
{
    *state += UINT64_C(0x9E3779B97F4A7C15);
    return avis_splitmix64_mix(*state);
}

static inline double avis_probe_unit(uint64_t *state)
{
    /* separate statements: the order of the four draws is fixed (not left to the compiler) */
    const double c0 = ((double)(avis_splitmix64(state) >> 12) + 0.5) * 0x1p-52 - 0.5;
    const double c1 = ((double)(avis_splitmix64(state) >> 12) + 0.5) * 0x1p-52 - 0.5;
    const double c2 = ((double)(avis_splitmix64(state) >> 12) + 0.5) * 0x1p-52 - 0.5;
    const double c3 = ((double)(avis_splitmix64(state) >> 12) + 0.5) * 0x1p-52 - 0.5;
    return (((c0 + c1) + c2) + c3) * 1.7320508075688772;
}

/* ------------------------------------------------------------------------------------------
 * FxLMS (seed 004 eqs. 4.4, 4.13, 4.17, 4.18) with on-line secondary-path identification
 * (avis_fxlms_init_ident), or with a fixed model V (avis_fxlms_init: no probe, V not adapted,
 * the Python FxLMS with aux_std = 0, n_h = 0).  Same arithmetic as
 * avis_design.adaptive.fxlms.FxLMS.command + update (the Python runtime FxLMSRuntime.step),
 * the sums over taps in the 16-lane order of avis__dot (equal to rounding; the probe noise is
 * bit for bit):
 *   f_m       = sum_r sum_j W[m, r, j] u_r(k - j)
 *   xi_m(k)   = avis_probe_unit(&probe) * aux_std  (m = 0..n_act-1; only with e, aux_std > 0)
 *   command   = f_m + xi_m                                    (returned in f)
 * with the error sample e(k):
 *   eps_i     = e_i - sum_m sum_j V[i, m, j] xi_m(k - j)         (modelling error)
 *   g_imr(k)  = sum_j V[i, m, j] u_r(k - j) (V before this sample's update), into its history
 *   P        += |g(k)|^2 - |g(k - n_w)|^2   (running power of the history)
 *   if identifying (aux_std > 0, mu_v > 0):
 *     n_h > 0: epsv_i = eps_i - sum_r sum_{j<n_h} H[i, r, j] u_r(k - j),
 *              H += 2 mu_h' (epsv_i u_r(k - j)),  mu_h' = mu_h / (|u_h|^2 + eps) if normalized
 *     else epsv = eps
 *     V[i,m,j] += 2 mu_v' (epsv_i xi_m(k - j)),  mu_v' = mu_v / (n_act n_v aux_std^2) if normalized
 *   if adapting: W[m,r,j] = (1 - leak) W[m,r,j] - 2 mu' (sum_i err_i g_imr(k - j)),
 *     err = eps (remove_aux) or e,  mu' = mu_w / (max(P, 0) + eps) if normalized, else mu_w
 * Divergence (adapting or identifying, and a non-finite eps or a non-finite new weight of H, V
 * or W): the whole update is discarded (every new weight is checked before any is written),
 * adaptation and identification stop, diverged_at = k, AVIS_DIVERGED.
 * Work: avis_fxlms_work_size(&cfg) (fixed V) or avis_fxlms_ident_work_size(&cfg, &id) doubles,
 * caller-owned.  Without e (NULL): the frozen FIR output, no probe, the generator does not move.
 * Tables: the exported header <P>.h gives avis_fxlms_config_t (<P>_AD_CONFIG) and, for a file
 * that identifies on line (<P>_AD_IDENTIFYING 1), the identification part <P>_AD_IDENT_CONFIG,
 * <P>_AD_IDENT_WORK (avis_design.export.formats.fxlms_ident_header).
 * Usage:  avis_fxlms_config_t cfg = P_AD_CONFIG;  avis_fxlms_ident_config_t id = P_AD_IDENT_CONFIG;
 *         static double work[P_AD_IDENT_WORK];  avis_fxlms_init_ident(&s, &cfg, &id, work);
 *         each sample: avis_fxlms_step(&s, u, e_or_NULL, f)  -- f is the command incl. the probe.
 * ------------------------------------------------------------------------------------------ */
typedef struct {
    int n_ref, n_act, n_err, n_w, n_v;
    double mu_w, leak, eps;
    int normalized, adapting;
    const double *W0; /* n_act x n_ref x n_w, row-major */
    const double *V;  /* n_err x n_act x n_v: the model (initial model when identifying) */
} avis_fxlms_config_t;

typedef struct {              /* the identification part of the controller file's FxLMS section */
    int n_h;                  /* taps of the tone-removal filter H (0: none) */
    double mu_v, aux_std, mu_h;
    int remove_aux, identifying;
    uint64_t probe_state;     /* generator position: the file's probe_state (16 hex digits) */
    const double *H0;         /* n_err x n_ref x n_h, row-major (NULL if n_h = 0) */
} avis_fxlms_ident_config_t;

typedef struct {
    avis_fxlms_config_t c;
    avis_fxlms_ident_config_t id;
    int nh;                   /* history length max(n_w, n_v) */
    double *W, *uh, *gh;      /* weights; u history n_ref x nh; g history n_err x n_act x n_ref x n_w */
    double *Vw;               /* identifying: the adapted model (work); NULL with a fixed V */
    const double *V;          /* the model in use (Vw or c.V) */
    double *xh, *H, *xi, *eps, *epsv; /* xi history n_act x n_v; H; per-sample scratch (identifying only) */
    double g_power, step_v;
    uint64_t probe;
    long k;
    int adapting, identifying;
    long diverged_at;
    int packed;               /* 1: avis_fxlms_init_packed (fixed V, the layout below), 0: the plain layout */
    long ul, gl, upos, gpos;  /* length of each u / g history row and the start of its window (u(k) at
                               * uh[r * ul + upos], g_imr(k) at gh[((i M + m) R + r) gl + gpos]; plain
                               * layout: ul = nh, gl = n_w, positions 0, histories shifted each sample) */
    long vrows;               /* packed: rows of VT (n_err n_act padded) */
    double *VT, *gz;          /* packed: V column-major (column j: V[i, m, j] over (i, m)); g of each reference
                               * (identifying packed: VT NULL, gz the n_err n_act n_ref new g of the sample) */
    int gpend, ghalf;         /* packed fixed V: 1 if gp holds the half ghalf (0, 1) of g for the next sample */
    double *gp, *gq;          /* packed fixed V: that half and the next one (R vrows each, swapped) */
    long xl, xpos;            /* probe history row length and window start (xi_m(k) at xh[m xl + xpos]) */
    int vpend;                /* identifying packed: 1 if the V update of the last sample is pending: */
    double vc, *vpe;          /* V[i, m, j] += vc (vpe[i] xi_m(k - j)), applied in the next sample's pass
                               * (avis_fxlms_model gives the model with it) */
    double vbound;            /* identifying packed: an upper bound of max |V| (see avis_fxlms_init_ident_packed) */
} avis_fxlms_t;

static inline long avis_fxlms_work_size(const avis_fxlms_config_t *c)
{
    const long nh = c->n_w > c->n_v ? c->n_w : c->n_v;
    return (long)c->n_act * c->n_ref * c->n_w + (long)c->n_ref * nh + (long)c->n_err * c->n_act * c->n_ref * c->n_w;
}

static inline long avis_fxlms_ident_work_size(const avis_fxlms_config_t *c, const avis_fxlms_ident_config_t *id)
{
    return avis_fxlms_work_size(c) + (long)c->n_err * c->n_act * c->n_v + (long)c->n_act * c->n_v +
           (long)c->n_err * c->n_ref * id->n_h + c->n_act + 2L * c->n_err;
}

/* Doubles of work for avis_fxlms_init_packed: W, the u and g histories as rings of twice their
 * length (the window moves back one place per sample and is copied back to the end once per
 * length + 1 samples: no shift of the whole history each sample), V packed column-major
 * (AVIS_PMV_ROWS(n_err n_act) x n_v), g of every reference and two half sums of it (the pending
 * and the next, see avis_fxlms__filtered_ref), 8 of slack for the alignment.
 * For a generated header <P>.h:  static double work[AVIS_FXLMS_PACKED_WORK(P)]; */
#define AVIS_FXLMS_PACKED_SIZE(R, M, K, Nw, Nv)                                                   \
    ((long)(M) * (R) * (Nw) + 2L * (R) * ((Nw) > (Nv) ? (Nw) : (Nv)) + 2L * (K) * (M) * (R) * (Nw) + \
     AVIS_PMV_ROWS((long)(K) * (M)) * ((long)(Nv) + 3L * (R)) + 8L)
#define AVIS_FXLMS_PACKED_WORK(P)                                                                 \
    AVIS_FXLMS_PACKED_SIZE(P##_AD_N_REF, P##_AD_N_ACT, P##_AD_N_ERR, P##_AD_N_W, P##_AD_N_V)

static inline long avis_fxlms_packed_work_size(const avis_fxlms_config_t *c)
{
    return AVIS_FXLMS_PACKED_SIZE(c->n_ref, c->n_act, c->n_err, c->n_w, c->n_v);
}

static inline void avis_fxlms_reset(avis_fxlms_t *s)
{
    const avis_fxlms_config_t *c = &s->c;
    long i;
    const long nw = (long)c->n_act * c->n_ref * c->n_w, ng = (long)c->n_err * c->n_act * c->n_ref * s->gl;
    for (i = 0; i < nw; ++i) s->W[i] = c->W0[i];
    for (i = 0; i < (long)c->n_ref * s->ul; ++i) s->uh[i] = 0.0;
    for (i = 0; i < ng; ++i) s->gh[i] = 0.0;
    s->upos = s->packed ? s->ul - s->nh : 0;
    s->gpos = s->packed ? s->gl - c->n_w : 0;
    s->xpos = s->packed ? s->xl - (c->n_v + 1L) : 0;
    s->vpend = s->gpend = s->ghalf = 0;
    s->vc = s->vbound = 0.0;
    if (s->Vw) {
        for (i = 0; i < (long)c->n_err * c->n_act * c->n_v; ++i) {
            s->Vw[i] = c->V[i];
            if (fabs(c->V[i]) > s->vbound) s->vbound = fabs(c->V[i]);
        }
        for (i = 0; i < (long)c->n_act * s->xl; ++i) s->xh[i] = 0.0;
        for (i = 0; i < (long)c->n_err * c->n_ref * s->id.n_h; ++i) s->H[i] = s->id.H0[i];
    }
    s->g_power = 0.0;
    s->probe = s->id.probe_state;
    s->k = 0;
    s->adapting = c->adapting;
    s->identifying = s->Vw ? s->id.identifying : 0;
    s->diverged_at = -1;
}

/* id = NULL: fixed model V (no probe, no identification), as avis_fxlms_init. */
static inline int avis_fxlms_init_ident(avis_fxlms_t *s, const avis_fxlms_config_t *c,
                                        const avis_fxlms_ident_config_t *id, double *work)
{
    if (!s || !c || !work || !c->W0 || !c->V || c->n_ref < 1 || c->n_act < 1 || c->n_err < 1 || c->n_w < 1 ||
        c->n_v < 1 || !(c->leak >= 0.0 && c->leak < 1.0) || !(c->mu_w >= 0.0))
        return AVIS_EINVAL;
    s->c = *c;
    s->nh = c->n_w > c->n_v ? c->n_w : c->n_v;
    if (id) {
        if (id->n_h < 0 || id->n_h > s->nh || (id->n_h > 0 && !id->H0) || !(id->mu_v >= 0.0) ||
            !(id->aux_std >= 0.0) || !(id->mu_h >= 0.0))
            return AVIS_EINVAL;
        s->id = *id;
    } else {
        memset(&s->id, 0, sizeof s->id);
        s->id.remove_aux = 1;
    }
    s->packed = 0;
    s->ul = s->nh;
    s->gl = c->n_w;
    s->xl = c->n_v;
    s->VT = s->gz = s->vpe = s->gp = s->gq = NULL;
    s->vrows = 0;
    s->W = work;
    s->uh = s->W + (long)c->n_act * c->n_ref * c->n_w;
    s->gh = s->uh + (long)c->n_ref * s->nh;
    s->Vw = s->xh = s->H = s->xi = s->eps = s->epsv = NULL;
    s->V = c->V;
    s->step_v = 0.0;
    if (id) {
        s->Vw = s->gh + (long)c->n_err * c->n_act * c->n_ref * c->n_w;
        s->xh = s->Vw + (long)c->n_err * c->n_act * c->n_v;
        s->H = s->xh + (long)c->n_act * c->n_v;
        s->xi = s->H + (long)c->n_err * c->n_ref * id->n_h;
        s->eps = s->xi + c->n_act;
        s->epsv = s->eps + c->n_err;
        s->V = s->Vw;
        if (id->aux_std > 0.0) /* (n_act n_v) aux_std^2, the Python's order of the product */
            s->step_v = c->normalized ? id->mu_v / ((double)((long)c->n_act * c->n_v) * (id->aux_std * id->aux_std))
                                      : id->mu_v;
    }
    avis_fxlms_reset(s);
    return AVIS_OK;
}

static inline int avis_fxlms_init(avis_fxlms_t *s, const avis_fxlms_config_t *c, double *work)
{
    return avis_fxlms_init_ident(s, c, NULL, work);
}

/* The fast path for a fixed model V (as avis_fxlms_init): work of nwork >=
 * avis_fxlms_packed_work_size(c) doubles (AVIS_FXLMS_PACKED_WORK(P)); the filtered reference
 * g = V u runs on V packed column-major, in two halves of the taps each read once for two
 * consecutive samples (avis_fxlms__filtered_ref: serial sums over the taps of each half, then
 * (half 0 + tap 0) + half 1), the histories are rings (see AVIS_FXLMS_PACKED_SIZE); W stays
 * W[m][r][j] at s->W.  The command and the W update do the operations of the plain path in its
 * order. */
static inline int avis_fxlms_init_packed(avis_fxlms_t *s, const avis_fxlms_config_t *c, double *work, long nwork)
{
    double *p;
    uintptr_t mis;
    long KM;
    if (!c || nwork < avis_fxlms_packed_work_size(c) || avis_fxlms_init_ident(s, c, NULL, work) != AVIS_OK)
        return AVIS_EINVAL; /* the size first: init_ident writes into work */
    KM = (long)c->n_err * c->n_act;
    s->packed = 1;
    s->ul = 2L * s->nh;
    s->gl = 2L * c->n_w;
    s->uh = s->W + (long)c->n_act * c->n_ref * c->n_w;
    s->gh = s->uh + (long)c->n_ref * s->ul;
    p = s->gh + KM * c->n_ref * s->gl;
    mis = (uintptr_t)p % 64u;
    if (mis % sizeof(double) == 0 && mis) p += (64u - mis) / sizeof(double);
    s->vrows = AVIS_PMV_PAD_(KM);
    s->VT = p;
    s->gz = p + s->vrows * c->n_v;
    s->gp = s->gz + s->vrows * c->n_ref;
    s->gq = s->gp + s->vrows * c->n_ref;
    memset(s->VT, 0, (size_t)(s->vrows * c->n_v) * sizeof(double));
    avis__pack(s->VT, s->vrows, 0, 0, c->V, KM, c->n_v, c->n_v);
    avis_fxlms_reset(s);
    return AVIS_OK;
}

/* Doubles of work for avis_fxlms_init_ident_packed: W, the u and g histories as rings of twice
 * their length (see AVIS_FXLMS_PACKED_SIZE), the probe history as rings of 2 (n_v + 1), V, H,
 * the per-sample scratch (xi, eps, epsv, the pending V step, the n_err n_act n_ref new g) and 8 of
 * slack for the alignment.  For a generated header <P>.h of an identifying section:
 *     static double work[AVIS_FXLMS_IDENT_PACKED_WORK(P)]; */
#define AVIS_FXLMS_IDENT_PACKED_SIZE(R, M, K, Nw, Nv, Nh)                                         \
    ((long)(M) * (R) * (Nw) + 2L * (R) * ((Nw) > (Nv) ? (Nw) : (Nv)) + 2L * (K) * (M) * (R) * (Nw) + \
     (long)(K) * (M) * (Nv) + 2L * (M) * ((Nv) + 1L) + (long)(K) * (R) * (Nh) + (M) + 3L * (K) +     \
     (long)(K) * (M) * (R) + 8L)
#define AVIS_FXLMS_IDENT_PACKED_WORK(P)                                                           \
    AVIS_FXLMS_IDENT_PACKED_SIZE(P##_AD_N_REF, P##_AD_N_ACT, P##_AD_N_ERR, P##_AD_N_W, P##_AD_N_V, P##_AD_N_H)

/* the pending V step is taken as exactly finite without the exact check while the bound of
 * max |V| after it stays below this (see avis_fxlms_init_ident_packed) */
#ifndef AVIS_FXLMS_VBOUND_LIMIT
#define AVIS_FXLMS_VBOUND_LIMIT 0x1p1020
#endif

static inline long avis_fxlms_ident_packed_work_size(const avis_fxlms_config_t *c, const avis_fxlms_ident_config_t *id)
{
    return AVIS_FXLMS_IDENT_PACKED_SIZE(c->n_ref, c->n_act, c->n_err, c->n_w, c->n_v, id ? id->n_h : 0);
}

/* The fast path of on-line identification (as avis_fxlms_init_ident; id = NULL: as
 * avis_fxlms_init_packed): work of nwork >= avis_fxlms_ident_packed_work_size(c, id) doubles
 * (AVIS_FXLMS_IDENT_PACKED_WORK(P)).  The u, g and probe histories are rings (no shift per
 * sample); V stays V[i][m][j] row-major at s->V (as W and H), and each sample makes one pass
 * over it: the V step of the previous sample, V += c2v (epsv_i xi_m(k - 1 - j)), is applied
 * value by value just before the value is read for this sample's modelling error eps and
 * filtered reference g (avis__vpass2: two errors at a time, avis__vpass_upd).  The V step of
 * sample k is decided at sample k, as on the plain path: the update of k (W, H and V) is
 * committed only if every new weight is finite.  For V this is known without computing the new values while
 *     bound' = (vbound + c2v (max_i |epsv_i| * 3.5 aux_std)) (1 + 2^-40) < AVIS_FXLMS_VBOUND_LIMIT
 * (2^1020; |xi| < 3.5 aux_std by construction of avis_probe_unit, vbound >= max |V| from the
 * reset on): then every |V + c2v (epsv_i xi)| stays below the limit, and vbound = bound'; else
 * the exact check runs (avis__axpy_absmax, the new values computed and not written) and vbound
 * becomes their exact max.  The pending step is applied at the next step (or by avis_fxlms_step
 * without e, before its probe sample); avis_fxlms_model returns the model with it.
 * Every operation is the plain path's (avis__dot's 16-lane sums, the same H, V and W updates)
 * except eps_i: its partial sums run over (m, j) as one dot product per actuator m, carried
 * from one m to the next -- the plain path's order exactly when n_v is a multiple of 16 (then
 * both give the same bits), else its last n_v mod 16 terms of every m go to the trailing blocks
 * (within the same rounding bound).  EINVAL also for a too small nwork. */
static inline int avis_fxlms_init_ident_packed(avis_fxlms_t *s, const avis_fxlms_config_t *c,
                                               const avis_fxlms_ident_config_t *id, double *work, long nwork)
{
    double *p;
    uintptr_t mis;
    long KMR, KMV;
    if (!id) return avis_fxlms_init_packed(s, c, work, nwork);
    if (!c || nwork < avis_fxlms_ident_packed_work_size(c, id) || avis_fxlms_init_ident(s, c, id, work) != AVIS_OK)
        return AVIS_EINVAL; /* the size first: init_ident writes into work */
    KMR = (long)c->n_err * c->n_act * c->n_ref;
    KMV = (long)c->n_err * c->n_act * c->n_v;
    s->packed = 1;
    s->ul = 2L * s->nh;
    s->gl = 2L * c->n_w;
    s->xl = 2L * (c->n_v + 1L);
    s->uh = s->W + (long)c->n_act * c->n_ref * c->n_w;
    s->gh = s->uh + (long)c->n_ref * s->ul;
    p = s->gh + KMR * s->gl;
    mis = (uintptr_t)p % 64u;
    if (mis % sizeof(double) == 0 && mis) p += (64u - mis) / sizeof(double);
    s->Vw = p; p += KMV;
    s->xh = p; p += (long)c->n_act * s->xl;
    s->H = p; p += (long)c->n_err * c->n_ref * id->n_h;
    s->xi = p; p += c->n_act;
    s->eps = p; p += c->n_err;
    s->epsv = p; p += c->n_err;
    s->vpe = p; p += c->n_err;
    s->gz = p;
    s->V = s->Vw;
    avis_fxlms_reset(s);
    return AVIS_OK;
}

/* The model in use, V[i][m][j] (n_err x n_act x n_v, row-major) into out: s->V, with the pending
 * step of avis_fxlms_init_ident_packed applied (the model the plain path holds after the same
 * samples; equal to s->V on the other paths). */
static inline void avis_fxlms_model(const avis_fxlms_t *s, double *out)
{
    const avis_fxlms_config_t *c = &s->c;
    const long Nv = c->n_v;
    long i, m, j;
    for (i = 0; i < c->n_err; ++i)
        for (m = 0; m < c->n_act; ++m) {
            const double *v = s->V + (i * c->n_act + m) * Nv, *x = s->vpend ? s->xh + m * s->xl + s->xpos : NULL;
            for (j = 0; j < Nv; ++j) out[(i * c->n_act + m) * Nv + j] = x ? v[j] + s->vc * (s->vpe[i] * x[j]) : v[j];
        }
}

/* W update of FxLMS: pass 0 returns 0 if a new weight would not be finite, pass 1 writes them.
 * Per weight the sum over the errors i runs in order from 0 (the taps j, contiguous in the
 * g history, are the vectorised direction: blocks of 8 taps side by side). */
static inline int avis_fxlms__w_pass(avis_fxlms_t *s, const double *err, double c2, int commit)
{
    const avis_fxlms_config_t *c = &s->c;
    const int R = c->n_ref, M = c->n_act, K = c->n_err, Nw = c->n_w;
    const double keep = 1.0 - c->leak;
    const long stride = (long)M * R * s->gl; /* from error i to i + 1 in the g history */
    int i, m, r, j0, l;
    double bad = 0.0;
#if AVIS_SOSBANK_SIMD
    avis_vd_t_ badv = {0};
    double bl[AVIS_DOT_W_];
#endif
    for (m = 0; m < M; ++m)
        for (r = 0; r < R; ++r)
            for (j0 = 0; j0 < Nw; j0 += 8) {
                const int nj = Nw - j0 < 8 ? Nw - j0 : 8;
                const long w = ((long)m * R + r) * Nw + j0;
                const double *AVIS_RESTRICT_ g = s->gh + ((long)m * R + r) * s->gl + s->gpos + j0;
                double *AVIS_RESTRICT_ W = s->W + w;
                double acc[8] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
#if AVIS_SOSBANK_SIMD
                if (nj == 8) { /* the same operations lane by lane, 8 / W vectors */
                    const int L = AVIS_DOT_W_;
                    avis_vd_t_ a0 = {0}, a1 = {0}, a2 = {0}, a3 = {0}, x;
                    for (i = 0; i < K; ++i, g += stride) {
                        const double ei = err[i];
                        AVIS_VLD_(x, g); a0 += ei * x;
                        if (L < 8) { AVIS_VLD_(x, g + L); a1 += ei * x; }
                        if (L < 4) {
                            AVIS_VLD_(x, g + 2 * L); a2 += ei * x;
                            AVIS_VLD_(x, g + 3 * L); a3 += ei * x;
                        }
                    }
#define AVIS_FXLMS_WNEW_(q, a)                                                                    \
    {                                                                                             \
        AVIS_VLD_(x, W + (q) * L);                                                                \
        x = (c->leak != 0.0 ? x * keep : x) - c2 * (a);                                           \
        if (commit) AVIS_VST_(W + (q) * L, x);                                                    \
        else badv += x - x;                                                                       \
    }
                    AVIS_FXLMS_WNEW_(0, a0)
                    if (L < 8) AVIS_FXLMS_WNEW_(1, a1)
                    if (L < 4) { AVIS_FXLMS_WNEW_(2, a2) AVIS_FXLMS_WNEW_(3, a3) }
#undef AVIS_FXLMS_WNEW_
                    continue;
                }
#endif
                for (i = 0; i < K; ++i, g += stride) {
                    const double ei = err[i];
                    for (l = 0; l < nj; ++l) acc[l] += ei * g[l];
                }
                for (l = 0; l < nj; ++l) {
                    const double wn = (c->leak != 0.0 ? W[l] * keep : W[l]) - c2 * acc[l];
                    if (commit) W[l] = wn;
                    else bad += wn - wn; /* NaN unless finite (see avis__axpy_finite) */
                }
            }
#if AVIS_SOSBANK_SIMD
    AVIS_VST_(bl, badv);
    for (l = 0; l < AVIS_DOT_W_; ++l) bad += bl[l];
#endif
    return bad == 0.0;
}

/* move each of n rows (length L, window of w values at *pos) back by one place, the window
 * copied to the end of its row first when it reaches the start */
static inline void avis_fxlms__ring_back(double *h, long n, long L, long w, long *pos)
{
    long q;
    if (*pos == 0) {
        for (q = 0; q < n; ++q) memmove(h + q * L + L - w + 1, h + q * L, (size_t)(w - 1) * sizeof *h);
        *pos = L - w + 1;
    }
    *pos -= 1;
}

/* g = V u(k - j) of every reference into gz (packed fixed V).  The taps split into column 0,
 * H0 = [1, h) and H1 = [h, n_v) (h = 1 + (n_v - 1) / 2), each row
 *     g = (P0 + V[., 0] u(k)) + P1,   P0, P1 = the serial sums (avis__pmv) over H0, H1;
 * a sample computes one half for itself and the same half for the next sample (u(k + 1 - j) is
 * known for j >= 1) in one pass (avis__pmv2), the next sample the other half likewise: half of V
 * is read per sample, each value used twice.  After a sample without e (no pending half) both
 * halves are computed for the sample (and H0 for the next). */
static inline void avis_fxlms__filtered_ref(avis_fxlms_t *s)
{
    const int R = s->c.n_ref, Nv = s->c.n_v;
    const long rows = s->vrows, h = 1 + (Nv - 1) / 2, ul = s->ul;
    const long lo[2] = {1, h}, hi[2] = {h, Nv};
    const double *V = s->VT;
    long r, q;
    for (r = 0; r < R; ++r) {
        const double *uw = s->uh + r * ul + s->upos, uk = uw[0];
        double *g = s->gz + r * rows, *p = s->gp + r * rows, *n = s->gq + r * rows;
        int a = s->gpend ? 1 - s->ghalf : 0; /* the half computed now for this sample and the next */
        /* P_a(k) into g, P_a(k + 1) into n */
        avis__pmv2(V + lo[a] * rows, rows, hi[a] - lo[a], uw + lo[a], uw + lo[a] - 1, g, n);
        if (!s->gpend) avis__pmv(V + lo[1] * rows, rows, hi[1] - lo[1], uw + lo[1], p); /* P_1(k) */
        for (q = 0; q < rows; ++q) { /* p holds the other half for this sample */
            const double p0 = a == 0 ? g[q] : p[q], p1 = a == 0 ? p[q] : g[q];
            g[q] = (p0 + V[q] * uk) + p1;
        }
    }
    { /* the half computed now is the pending one of the next sample */
        double *t = s->gp;
        s->gp = s->gq;
        s->gq = t;
    }
    s->ghalf = s->gpend ? 1 - s->ghalf : 0;
    s->gpend = 1;
}

/* the step of avis_fxlms_init_packed (fixed V: no probe, no identification) */
static inline int avis_fxlms__step_packed(avis_fxlms_t *s, const double *u, const double *e, double *f)
{
    const avis_fxlms_config_t *c = &s->c;
    const int R = c->n_ref, M = c->n_act, K = c->n_err, Nw = c->n_w;
    const long ul = s->ul, gl = s->gl;
    int i, m, r, finite = 1;
    avis_fxlms__ring_back(s->uh, R, ul, s->nh, &s->upos); /* push u(k) */
    for (r = 0; r < R; ++r) s->uh[r * ul + s->upos] = u[r];
    for (m = 0; m < M; ++m) {
        double acc = 0.0;
        for (r = 0; r < R; ++r) acc += avis__dot(s->W + ((long)m * R + r) * Nw, s->uh + r * ul + s->upos, Nw);
        f[m] = acc;
    }
    s->k += 1;
    if (!e) {
        s->gpend = 0; /* the pending half of g belongs to this sample: dropped */
        return AVIS_OK;
    }
    { /* filtered reference g = V u(k - j) (packed, per reference), the power of its history */
        double add = 0.0, drop = 0.0;
        const long KM = (long)K * M;
        long q;
        avis_fxlms__filtered_ref(s);
        for (q = 0; q < KM * R; ++q) { /* the oldest value leaves the window: (i, m, r) in order */
            const double h = s->gh[q * gl + s->gpos + Nw - 1];
            drop += h * h;
        }
        avis_fxlms__ring_back(s->gh, KM * R, gl, Nw, &s->gpos);
        for (q = 0; q < KM; ++q)
            for (r = 0; r < R; ++r) {
                const double g = s->gz[r * s->vrows + q];
                s->gh[(q * R + r) * gl + s->gpos] = g;
                add += g * g;
            }
        s->g_power += add - drop;
    }
    if (!s->adapting) return AVIS_OK;
    for (i = 0; i < K; ++i)
        if (!isfinite(e[i])) finite = 0;
    if (finite) {
        const double step = c->normalized ? c->mu_w / ((s->g_power > 0.0 ? s->g_power : 0.0) + c->eps) : c->mu_w;
        finite = avis_fxlms__w_pass(s, e, 2.0 * step, 0);
        if (finite) avis_fxlms__w_pass(s, e, 2.0 * step, 1);
    }
    if (!finite) {
        s->adapting = 0;
        s->diverged_at = s->k - 1;
        return AVIS_DIVERGED;
    }
    return AVIS_OK;
}

/* the step of avis_fxlms_init_ident_packed: the operations of avis_fxlms__step_plain on the
 * rings, the pending V step, eps and g in one pass over V */
static inline int avis_fxlms__step_ident_packed(avis_fxlms_t *s, const double *u, const double *e, double *f)
{
    const avis_fxlms_config_t *c = &s->c;
    const int R = c->n_ref, M = c->n_act, K = c->n_err, Nw = c->n_w, Nv = c->n_v, Nh = s->id.n_h;
    const long ul = s->ul, gl = s->gl, xl = s->xl, MV = (long)M * Nv;
    const double aux = s->id.aux_std;
    const double *eps = e, *epsv, *uw, *xw;
    double *V = s->Vw;
    int i, m, r, j, ident, check, finite = 1, pend = s->vpend;
    double c2h = 0.0, c2v = 2.0 * s->step_v, c2w = 0.0;
    if (pend && !e) { /* no pass over V in this sample: the pending step now, on the probe window of its sample */
        for (i = 0; i < K; ++i)
            for (m = 0; m < M; ++m)
                avis__axpy(V + i * MV + (long)m * Nv, s->vc, s->vpe[i], s->xh + m * xl + s->xpos, Nv);
        s->vpend = pend = 0;
    }
    avis_fxlms__ring_back(s->uh, R, ul, s->nh, &s->upos); /* push u(k) */
    for (r = 0; r < R; ++r) s->uh[r * ul + s->upos] = u[r];
    uw = s->uh + s->upos; /* u_r(k - j) at uw[r ul + j] */
    for (m = 0; m < M; ++m) {
        double acc = 0.0;
        for (r = 0; r < R; ++r) acc += avis__dot(s->W + ((long)m * R + r) * Nw, uw + r * ul, Nw);
        f[m] = acc;
    }
    avis_fxlms__ring_back(s->xh, M, xl, Nv + 1L, &s->xpos); /* the probe xi(k) (generator order) */
    xw = s->xh + s->xpos; /* xi_m(k - j) at xw[m xl + j], j <= n_v */
    for (m = 0; m < M; ++m) {
        const double xi = (e && aux > 0.0) ? avis_probe_unit(&s->probe) * aux : 0.0;
        s->xh[m * xl + s->xpos] = xi;
        f[m] = f[m] + xi;
    }
    s->k += 1;
    if (!e) return AVIS_OK;
    /* one pass over V: the pending step (xi of the last sample: xw + 1), then with the model
     * before this sample's update eps_i = e_i - V_i . xi and g_imr = V_im . u_r */
    for (i = 0; i + 1 < K; i += 2) { /* the errors in pairs (avis__vpass2), the last of an odd count alone */
        double se[16] = {0.0}, se2[16] = {0.0}, te = 0.0, te2 = 0.0;
        for (m = 0; m < M; ++m) {
            double *v = V + i * MV + (long)m * Nv, *v2 = v + MV;
            double *gq = s->gz + ((long)i * M + m) * R, *gq2 = gq + (long)M * R;
            const double *x = xw + m * xl;
            if (pend)
                avis__vpass2(v, v2, 1, s->vc, s->vpe[i], s->vpe[i + 1], x + 1, se, &te, se2, &te2, x, uw, Nv, gq, gq2);
            else
                avis__vpass2(v, v2, 0, 0.0, 0.0, 0.0, x + 1, se, &te, se2, &te2, x, uw, Nv, gq, gq2);
            for (r = 1; r < R; ++r) {
                gq[r] = avis__dot(v, uw + r * ul, Nv);
                gq2[r] = avis__dot(v2, uw + r * ul, Nv);
            }
        }
        if (aux > 0.0) {
            s->eps[i] = e[i] - avis__dot_sum(se, te);
            s->eps[i + 1] = e[i + 1] - avis__dot_sum(se2, te2);
        }
    }
    for (; i < K; ++i) {
        double se[16] = {0.0}, te = 0.0;
        for (m = 0; m < M; ++m) {
            double *v = V + i * MV + (long)m * Nv, *gq = s->gz + ((long)i * M + m) * R;
            const double *x = xw + m * xl;
            gq[0] = pend ? avis__vpass_upd(v, s->vc, s->vpe[i], x + 1, &se[0], &te, x, uw, Nv)
                         : avis__vpass(&se[0], &te, v, x, uw, Nv);
            for (r = 1; r < R; ++r) gq[r] = avis__dot(v, uw + r * ul, Nv);
        }
        if (aux > 0.0) s->eps[i] = e[i] - avis__dot_sum(se, te);
    }
    s->vpend = 0;
    if (aux > 0.0) eps = s->eps; /* without a probe eps = e - V 0 = e exactly */
    { /* the g history and its running power, (i, m, r) in order as the plain path */
        double add = 0.0, drop = 0.0;
        const long KMR = (long)K * M * R;
        long q;
        for (q = 0; q < KMR; ++q) {
            const double h = s->gh[q * gl + s->gpos + Nw - 1];
            drop += h * h;
        }
        avis_fxlms__ring_back(s->gh, KMR, gl, Nw, &s->gpos);
        for (q = 0; q < KMR; ++q) {
            const double g = s->gz[q];
            s->gh[q * gl + s->gpos] = g;
            add += g * g;
        }
        s->g_power += add - drop;
    }
    ident = s->identifying && aux > 0.0 && s->id.mu_v > 0.0;
    check = s->adapting || s->identifying;
    if (!check) return AVIS_OK;
    for (i = 0; i < K; ++i)
        if (!isfinite(eps[i])) finite = 0;
    epsv = eps;
    if (ident && finite) { /* every new H and V weight is checked before any is written */
        double emax = 0.0, vb;
        if (Nh) {
            double pw = 0.0;
            for (r = 0; r < R; ++r)
                for (j = 0; j < Nh; ++j) pw += uw[r * ul + j] * uw[r * ul + j];
            c2h = 2.0 * (c->normalized ? s->id.mu_h / (pw + c->eps) : s->id.mu_h);
            for (i = 0; i < K; ++i) {
                const double *hw = s->H + (long)i * R * Nh;
                double acc = 0.0;
                for (r = 0; r < R; ++r)
                    for (j = 0; j < Nh; ++j) acc += hw[r * Nh + j] * uw[r * ul + j];
                s->epsv[i] = eps[i] - acc;
                for (r = 0; r < R; ++r)
                    for (j = 0; j < Nh; ++j)
                        if (!isfinite(hw[r * Nh + j] + c2h * (s->epsv[i] * uw[r * ul + j]))) finite = 0;
            }
            epsv = s->epsv;
        }
        for (i = 0; i < K; ++i)
            if (fabs(epsv[i]) > emax) emax = fabs(epsv[i]);
        vb = (s->vbound + c2v * (emax * (3.5 * aux))) * (1.0 + 0x1p-40);
        if (finite && !(vb < AVIS_FXLMS_VBOUND_LIMIT)) { /* the exact check (rare) */
            vb = 0.0;
            for (i = 0; i < K && finite; ++i)
                for (m = 0; m < M && finite; ++m) {
                    const double mx = avis__axpy_absmax(V + i * MV + (long)m * Nv, c2v, epsv[i], xw + m * xl, Nv);
                    if (mx - mx != 0.0) finite = 0;
                    else if (mx > vb) vb = mx;
                }
        }
        s->vbound = finite ? vb : s->vbound;
    }
    if (s->adapting && finite) {
        const double step = c->normalized ? c->mu_w / ((s->g_power > 0.0 ? s->g_power : 0.0) + c->eps) : c->mu_w;
        c2w = 2.0 * step;
        finite = avis_fxlms__w_pass(s, s->id.remove_aux ? eps : e, c2w, 0);
    }
    if (!finite) {
        s->adapting = 0;
        s->identifying = 0;
        s->diverged_at = s->k - 1;
        return AVIS_DIVERGED;
    }
    if (ident) { /* commit H, V (pending: applied in the next pass), then W */
        for (i = 0; i < K && Nh; ++i) {
            double *hw = s->H + (long)i * R * Nh;
            for (r = 0; r < R; ++r)
                for (j = 0; j < Nh; ++j) hw[r * Nh + j] += c2h * (epsv[i] * uw[r * ul + j]);
        }
        for (i = 0; i < K; ++i) s->vpe[i] = epsv[i];
        s->vc = c2v;
        s->vpend = 1;
    }
    if (s->adapting) avis_fxlms__w_pass(s, s->id.remove_aux ? eps : e, c2w, 1);
    return AVIS_OK;
}

/* the step of avis_fxlms_init / avis_fxlms_init_ident */
static inline int avis_fxlms__step_plain(avis_fxlms_t *s, const double *u, const double *e, double *f)
{
    const avis_fxlms_config_t *c = &s->c;
    const int R = c->n_ref, M = c->n_act, K = c->n_err, Nw = c->n_w, Nv = c->n_v, nh = s->nh, Nh = s->id.n_h;
    const int MV = M * Nv;
    const double aux = s->id.aux_std;
    const double *V = s->V, *eps = e, *epsv;
    int i, m, r, j, ident, check, finite = 1;
    double c2h = 0.0, c2v = 2.0 * s->step_v, c2w = 0.0;
    for (r = 0; r < R; ++r) { /* push u(k) */
        double *h = s->uh + (long)r * nh;
        memmove(h + 1, h, (size_t)(nh - 1) * sizeof *h);
        h[0] = u[r];
    }
    for (m = 0; m < M; ++m) {
        double acc = 0.0;
        for (r = 0; r < R; ++r) acc += avis__dot(s->W + ((long)m * R + r) * Nw, s->uh + (long)r * nh, Nw);
        f[m] = acc;
    }
    if (s->xh) { /* the probe xi(k), channel by channel (the generator's order), into its history */
        for (m = 0; m < M; ++m) {
            double *h = s->xh + (long)m * Nv;
            const double xi = (e && aux > 0.0) ? avis_probe_unit(&s->probe) * aux : 0.0;
            memmove(h + 1, h, (size_t)(Nv - 1) * sizeof *h);
            h[0] = xi;
            f[m] = f[m] + xi;
        }
    }
    s->k += 1;
    if (!e) return AVIS_OK;
    if (s->xh && aux > 0.0) { /* modelling error; without a probe eps = e - V 0 = e exactly */
        for (i = 0; i < K; ++i) s->eps[i] = e[i] - avis__dot(V + (long)i * MV, s->xh, MV);
        eps = s->eps;
    }
    { /* filtered reference with the model before this sample's update; running power */
        double add = 0.0, drop = 0.0;
        for (i = 0; i < K; ++i)
            for (m = 0; m < M; ++m)
                for (r = 0; r < R; ++r) {
                    double *h = s->gh + (((long)i * M + m) * R + r) * Nw;
                    const double g = avis__dot(V + ((long)i * M + m) * Nv, s->uh + (long)r * nh, Nv);
                    drop += h[Nw - 1] * h[Nw - 1];
                    memmove(h + 1, h, (size_t)(Nw - 1) * sizeof *h);
                    h[0] = g;
                    add += g * g;
                }
        s->g_power += add - drop;
    }
    ident = s->identifying && aux > 0.0 && s->id.mu_v > 0.0;
    check = s->adapting || s->identifying;
    if (!check) return AVIS_OK;
    for (i = 0; i < K; ++i)
        if (!isfinite(eps[i])) finite = 0;
    epsv = eps;
    if (ident && finite) { /* every new H and V weight is checked before any is written */
        if (Nh) {
            double pw = 0.0;
            for (r = 0; r < R; ++r)
                for (j = 0; j < Nh; ++j) pw += s->uh[(long)r * nh + j] * s->uh[(long)r * nh + j];
            c2h = 2.0 * (c->normalized ? s->id.mu_h / (pw + c->eps) : s->id.mu_h);
            for (i = 0; i < K; ++i) {
                const double *hw = s->H + (long)i * R * Nh;
                double acc = 0.0;
                for (r = 0; r < R; ++r)
                    for (j = 0; j < Nh; ++j) acc += hw[r * Nh + j] * s->uh[(long)r * nh + j];
                s->epsv[i] = eps[i] - acc;
                for (r = 0; r < R; ++r)
                    for (j = 0; j < Nh; ++j)
                        if (!isfinite(hw[r * Nh + j] + c2h * (s->epsv[i] * s->uh[(long)r * nh + j]))) finite = 0;
            }
            epsv = s->epsv;
        }
        for (i = 0; i < K && finite; ++i) finite = avis__axpy_finite(s->Vw + (long)i * MV, c2v, epsv[i], s->xh, MV);
    }
    if (s->adapting && finite) {
        const double step = c->normalized ? c->mu_w / ((s->g_power > 0.0 ? s->g_power : 0.0) + c->eps) : c->mu_w;
        c2w = 2.0 * step;
        finite = avis_fxlms__w_pass(s, s->id.remove_aux ? eps : e, c2w, 0);
    }
    if (!finite) {
        s->adapting = 0;
        s->identifying = 0;
        s->diverged_at = s->k - 1;
        return AVIS_DIVERGED;
    }
    if (ident) { /* commit H, V (the Python order: H, V, then W) */
        for (i = 0; i < K && Nh; ++i) {
            double *hw = s->H + (long)i * R * Nh;
            for (r = 0; r < R; ++r)
                for (j = 0; j < Nh; ++j) hw[r * Nh + j] += c2h * (epsv[i] * s->uh[(long)r * nh + j]);
        }
        for (i = 0; i < K; ++i) avis__axpy(s->Vw + (long)i * MV, c2v, epsv[i], s->xh, MV);
    }
    if (s->adapting) avis_fxlms__w_pass(s, s->id.remove_aux ? eps : e, c2w, 1);
    return AVIS_OK;
}

/* One sample: reference u (n_ref) -> command f (n_act, incl. the probe); with e (n_err) the update. */
static inline int avis_fxlms_step(avis_fxlms_t *s, const double *u, const double *e, double *f)
{
    if (!s->packed) return avis_fxlms__step_plain(s, u, e, f);
    return s->Vw ? avis_fxlms__step_ident_packed(s, u, e, f) : avis_fxlms__step_packed(s, u, e, f);
}

#endif /* AVIS_ADAPTIVE_H */
