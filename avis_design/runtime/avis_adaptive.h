/*
 * avis_adaptive.h -- header-only C99 on-line adaptation for avis_design controller files:
 * FeAF of seed 000 eqs. 22-28 with the NLMS gain law (avis_feaf_*), and FxLMS of seed 004
 * with a fixed secondary-path model (avis_fxlms_*, at the end).  Double precision only.
 *
 * Runs the `adaptation` section of a controller file, as rendered into the generated header
 * <PREFIX>.h (macros and tables <PREFIX>_AD_*, see docs/controller_file.md), with the same
 * arithmetic, in the same order, as the Python runtime avis_design.runtime.adaptive.FeAFRuntime:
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
 * No allocation and no I/O: the caller passes one work buffer of avis_feaf_work_size(...)
 * doubles.  The fixed feedforward of the same file (coefficients.state_space: <PREFIX>_A ...)
 * runs with avis_ss_step from avis_runtime.h, included here.
 *
 * Usage (generated header STAGE_FEAF.h):
 *     avis_feaf_config_t cfg = STAGE_FEAF_AD_CONFIG;
 *     static double work[STAGE_FEAF_AD_WORK];
 *     avis_feaf_t s;
 *     if (avis_feaf_init(&s, &cfg, work) != AVIS_OK) ...;
 *     each sample: avis_feaf_step(&s, u, e_or_NULL, y);
 */
#ifndef AVIS_ADAPTIVE_H
#define AVIS_ADAPTIVE_H

#include <math.h>
#include <string.h>

#include "avis_runtime.h"

#define AVIS_ADAPTIVE_VERSION_MAJOR 1
#define AVIS_ADAPTIVE_VERSION_MINOR 0
#define AVIS_DIVERGED 1
#define AVIS_FEAF_MAX_LOOPS 8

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

static inline void avis_feaf_reset(avis_feaf_t *s)
{
    const avis_feaf_config_t *c = &s->c;
    int g, i, j, ob = 0, ow = 0;
    double sum = 0.0;
    avis_ss_reset(&s->basis);
    avis_ss_reset(&s->err);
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
    s->bound = c->divergence_factor * (sum + 1.0);
    s->k = 0;
    s->adapting = 1;
    s->diverged_at = -1;
}

static inline int avis_feaf_init(avis_feaf_t *s, const avis_feaf_config_t *c, double *work)
{
    int g, i;
    double *p = work;
    if (!s || !c || !work || c->nloops < 1 || c->nloops > AVIS_FEAF_MAX_LOOPS || c->nb < 1 || c->ne < 1)
        return AVIS_EINVAL;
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
    s->W0 = p;
    avis_feaf_reset(s);
    return AVIS_OK;
}

/* One sample: u (nu) -> y (ny); e (ne) or NULL (no update).  Returns AVIS_OK or, on the sample
 * where divergence is detected, AVIS_DIVERGED (the update is discarded, adaptation stops). */
static inline int avis_feaf_step(avis_feaf_t *s, const double *u, const double *e, double *y)
{
    const avis_feaf_config_t *c = &s->c;
    int g, i, j, ob, oo, ow, rc = AVIS_OK;
    const long k = s->k;
    const int update = e && s->adapting && k >= c->warmup && k >= 1;
    double dev = 0.0;
    int finite = 1;
    avis_ss_step(&s->basis, u, s->psi);
    for (i = 0; i < c->ny; ++i) y[i] = 0.0;
    for (g = 0, ob = 0, oo = 0, ow = 0; g < c->nloops; ++g) {
        const int no = c->loop_nout[g], nb = c->loop_nbasis[g];
        for (i = 0; i < nb; ++i) s->psi_s[ob + i] = s->psi[c->loop_basis[ob + i]] / c->loop_scale[ob + i];
        for (j = 0; j < no; ++j) {
            double acc = 0.0;
            for (i = 0; i < nb; ++i) acc += s->W[ow + j * nb + i] * s->psi_s[ob + i];
            y[c->loop_outputs[oo + j]] = acc;
        }
        ob += nb; oo += no; ow += no * nb;
    }
    if (e) avis_ss_step(&s->err, e, s->eps_raw);
    for (g = 0, ob = 0, oo = 0, ow = 0; g < c->nloops; ++g) {
        const int no = c->loop_nout[g], nb = c->loop_nbasis[g];
        const double *hb = c->loop_hb + 3 * g, *ha = c->loop_ha + 3 * g;
        for (j = 0; j < no; ++j) {
            const double yg = y[c->loop_outputs[oo + j]];
            double hy;
            if (e) {
                double ej = c->loop_sign[g] * s->eps_raw[c->loop_outputs[oo + j]];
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
    for (g = 0, ob = 0; g < c->nloops; ++g) { /* psi_f(k) for the update at k + 1 */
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
    s->k = k + 1;
    return rc;
}

/* Current weights of loop g in physical units (nout x nbasis, row-major) into out. */
static inline void avis_feaf_weights(const avis_feaf_t *s, int g, double *out)
{
    const avis_feaf_config_t *c = &s->c;
    int h, i, j, ob = 0, ow = 0;
    for (h = 0; h < g; ++h) { ob += c->loop_nbasis[h]; ow += c->loop_nout[h] * c->loop_nbasis[h]; }
    for (j = 0; j < c->loop_nout[g]; ++j)
        for (i = 0; i < c->loop_nbasis[g]; ++i)
            out[j * c->loop_nbasis[g] + i] = s->W[ow + j * c->loop_nbasis[g] + i] / c->loop_scale[ob + i];
}

/* ------------------------------------------------------------------------------------------
 * FxLMS (seed 004) with a fixed secondary-path model V: no probe noise, no V identification
 * (the Python FxLMS with aux_std = 0, n_h = 0).  Same arithmetic as FxLMS.command + update:
 *   f_m       = sum_r sum_j W[m, r, j] u_r(k - j)
 *   g_imr(k)  = sum_j V[i, m, j] u_r(k - j),  pushed into the filtered-reference history
 *   P        += |g(k)|^2 - |g(k - n_w)|^2   (running power of the history)
 *   W[m,r,j]  = (1 - leak) W[m,r,j] - 2 mu (sum_i e_i g_imr(k - j)),
 *               mu = mu_w / (max(P, 0) + eps) if normalized, else mu_w
 * Divergence (non-finite new weight): update discarded, adaptation stops, AVIS_DIVERGED.
 * Work: avis_fxlms_work_size(&cfg) doubles, caller-owned.
 * ------------------------------------------------------------------------------------------ */
typedef struct {
    int n_ref, n_act, n_err, n_w, n_v;
    double mu_w, leak, eps;
    int normalized, adapting;
    const double *W0; /* n_act x n_ref x n_w, row-major */
    const double *V;  /* n_err x n_act x n_v */
} avis_fxlms_config_t;

typedef struct {
    avis_fxlms_config_t c;
    int nh;                 /* history length max(n_w, n_v) */
    double *W, *uh, *gh;    /* weights; u history n_ref x nh; g history n_err x n_act x n_ref x n_w */
    double g_power;
    long k;
    int adapting;
    long diverged_at;
} avis_fxlms_t;

static inline long avis_fxlms_work_size(const avis_fxlms_config_t *c)
{
    const long nh = c->n_w > c->n_v ? c->n_w : c->n_v;
    return (long)c->n_act * c->n_ref * c->n_w + (long)c->n_ref * nh + (long)c->n_err * c->n_act * c->n_ref * c->n_w;
}

static inline void avis_fxlms_reset(avis_fxlms_t *s)
{
    const avis_fxlms_config_t *c = &s->c;
    long i;
    const long nw = (long)c->n_act * c->n_ref * c->n_w, ng = (long)c->n_err * c->n_act * c->n_ref * c->n_w;
    for (i = 0; i < nw; ++i) s->W[i] = c->W0[i];
    for (i = 0; i < (long)c->n_ref * s->nh; ++i) s->uh[i] = 0.0;
    for (i = 0; i < ng; ++i) s->gh[i] = 0.0;
    s->g_power = 0.0;
    s->k = 0;
    s->adapting = c->adapting;
    s->diverged_at = -1;
}

static inline int avis_fxlms_init(avis_fxlms_t *s, const avis_fxlms_config_t *c, double *work)
{
    if (!s || !c || !work || !c->W0 || !c->V || c->n_ref < 1 || c->n_act < 1 || c->n_err < 1 || c->n_w < 1 ||
        c->n_v < 1 || !(c->leak >= 0.0 && c->leak < 1.0) || !(c->mu_w >= 0.0))
        return AVIS_EINVAL;
    s->c = *c;
    s->nh = c->n_w > c->n_v ? c->n_w : c->n_v;
    s->W = work;
    s->uh = work + (long)c->n_act * c->n_ref * c->n_w;
    s->gh = s->uh + (long)c->n_ref * s->nh;
    avis_fxlms_reset(s);
    return AVIS_OK;
}

/* One sample: reference u (n_ref) -> command f (n_act); with e (n_err) the W update. */
static inline int avis_fxlms_step(avis_fxlms_t *s, const double *u, const double *e, double *f)
{
    const avis_fxlms_config_t *c = &s->c;
    const int R = c->n_ref, M = c->n_act, K = c->n_err, Nw = c->n_w, Nv = c->n_v, nh = s->nh;
    int i, m, r, j, pass;
    for (r = 0; r < R; ++r) { /* push u(k) */
        double *h = s->uh + (long)r * nh;
        for (j = nh - 1; j > 0; --j) h[j] = h[j - 1];
        h[0] = u[r];
    }
    for (m = 0; m < M; ++m) {
        double acc = 0.0;
        for (r = 0; r < R; ++r)
            for (j = 0; j < Nw; ++j) acc += s->W[((long)m * R + r) * Nw + j] * s->uh[(long)r * nh + j];
        f[m] = acc;
    }
    s->k += 1;
    if (!e) return AVIS_OK;
    { /* filtered reference with the model V, into its history; running power */
        double add = 0.0, drop = 0.0;
        for (i = 0; i < K; ++i)
            for (m = 0; m < M; ++m)
                for (r = 0; r < R; ++r) {
                    double *h = s->gh + (((long)i * M + m) * R + r) * Nw, g = 0.0;
                    for (j = 0; j < Nv; ++j) g += c->V[((long)i * M + m) * Nv + j] * s->uh[(long)r * nh + j];
                    drop += h[Nw - 1] * h[Nw - 1];
                    for (j = Nw - 1; j > 0; --j) h[j] = h[j - 1];
                    h[0] = g;
                    add += g * g;
                }
        s->g_power += add - drop;
    }
    if (!s->adapting) return AVIS_OK;
    {
        const double step = c->normalized ? c->mu_w / ((s->g_power > 0.0 ? s->g_power : 0.0) + c->eps) : c->mu_w;
        const double c2 = 2.0 * step, keep = 1.0 - c->leak;
        for (pass = 0; pass < 2; ++pass) /* pass 0 checks, pass 1 commits */
            for (m = 0; m < M; ++m)
                for (r = 0; r < R; ++r)
                    for (j = 0; j < Nw; ++j) {
                        const long w = ((long)m * R + r) * Nw + j;
                        double acc = 0.0, wn;
                        for (i = 0; i < K; ++i) acc += e[i] * s->gh[(((long)i * M + m) * R + r) * Nw + j];
                        wn = (c->leak != 0.0 ? s->W[w] * keep : s->W[w]) - c2 * acc;
                        if (pass == 0 && !isfinite(wn)) {
                            s->adapting = 0;
                            s->diverged_at = s->k - 1;
                            return AVIS_DIVERGED;
                        }
                        if (pass == 1) s->W[w] = wn;
                    }
    }
    return AVIS_OK;
}

#endif /* AVIS_ADAPTIVE_H */
