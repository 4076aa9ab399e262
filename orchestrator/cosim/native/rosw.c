/*
 * rosw.c - Rosenbrock-W integrator ROS34PW2 with embedded error control (see rosw.h).
 */
#include "rosw.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>


/* Rang & Angermann (2005), ROS34PW2, Table 3 (alpha_ij, gamma_ij, b_i, bhat_i). */
const RoswTableau ROSW_ROS34PW2 = {
    .name = "ROS34PW2",
    .kind = ROSW_KIND_STAGES,
    .gamma = 4.3586652150845900e-01,
    .alpha = {{0.0, 0.0, 0.0, 0.0},
              {8.7173304301691801e-01, 0.0, 0.0, 0.0},
              {8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0},
              {0.0, 0.0, 1.0, 0.0}},
    .gam = {{0.0, 0.0, 0.0, 0.0},
            {-8.7173304301691801e-01, 0.0, 0.0, 0.0},
            {-9.0338057013044082e-01, 5.4180672388095326e-02, 0.0, 0.0},
            {2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01, 0.0}},
    .b = {2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00,
          4.3586652150845900e-01},
    .bhat = {3.7810903145819369e-01, -9.6042292212423178e-02, 5.0000000000000000e-01,
             2.1793326075422950e-01},
    .a = {0.0, 0.0, 0.0, 0.0},
    .g = {0.0, 0.0, 0.0, 0.0},
    .order_embedded = 2,
};

/* Shampine & Reichelt (1997), section 4.1: d = 1 / (2 + sqrt 2). */
const RoswTableau ROSW_ROS23 = {
    .name = "ROS23 (ode23s)",
    .kind = ROSW_KIND_ODE23S,
    .gamma = 0.29289321881345247560,
    .order_embedded = 2,
};
#define ROS23_E32 7.41421356237309504880       /* 6 + sqrt 2 */

#define FAC_MIN 0.2          /* step-size change limits per step */
#define FAC_MAX 5.0
#define SAFETY 0.9
#define MAX_REJECTS 60

Rosw *rosw_new(size_t n, const RoswTableau *tab, double rtol, double atol, double h_max)
{
    Rosw *r;
    size_t i, j;
    if (n == 0) return NULL;
    r = (Rosw *)calloc(1, sizeof *r);
    if (!r) return NULL;
    r->n = n;
    r->tab = *tab;
    for (i = 0; i < ROSW_STAGES; ++i) {
        r->tab.a[i] = 0.0;
        r->tab.g[i] = tab->gamma;
        for (j = 0; j < i; ++j) {
            r->tab.a[i] += tab->alpha[i][j];
            r->tab.g[i] += tab->gam[i][j];
        }
    }
    r->rtol = rtol;
    r->atol = atol;
    r->h_max = h_max;
    r->jac_max_age = 50;
    r->J = (double *)calloc(n * n, sizeof(double));
    r->W = (double *)calloc(n * n, sizeof(double));
    r->Jcol = (double **)calloc(n, sizeof(double *));
    r->piv = (size_t *)calloc(n, sizeof(size_t));
    r->ft = (double *)calloc(n, sizeof(double));
    r->ystage = (double *)calloc(n, sizeof(double));
    r->fstage = (double *)calloc(n, sizeof(double));
    r->acc = (double *)calloc(n, sizeof(double));
    r->err = (double *)calloc(n, sizeof(double));
    r->ynew = (double *)calloc(n, sizeof(double));
    r->atol_v = (double *)calloc(n, sizeof(double));
    r->wt = (double *)calloc(n, sizeof(double));
    for (i = 0; i < ROSW_STAGES; ++i) r->k[i] = (double *)calloc(n, sizeof(double));
    if (!r->J || !r->W || !r->Jcol || !r->piv || !r->ft || !r->ystage ||
        !r->fstage || !r->acc || !r->err || !r->ynew || !r->wt || !r->atol_v || !r->k[0] || !r->k[1] ||
        !r->k[2] || !r->k[3]) {
        rosw_free(r);
        return NULL;
    }
    for (j = 0; j < n; ++j) r->atol_v[j] = atol;
    for (j = 0; j < n; ++j) {
        r->Jcol[j] = r->J + j * n;
    }
    return r;
}

void rosw_free(Rosw *r)
{
    size_t i;
    if (!r) return;
    free(r->J);
    free(r->W);
    free(r->Jcol);
    free(r->piv);
    free(r->ft);
    free(r->ystage);
    free(r->fstage);
    free(r->acc);
    free(r->err);
    free(r->ynew);
    free(r->wt);
    free(r->atol_v);
    for (i = 0; i < ROSW_STAGES; ++i) free(r->k[i]);
    free(r);
}

void rosw_invalidate_jacobian(Rosw *r)
{
    r->jac_valid = 0;
    r->W_h = 0.0;
}

static void weights(const Rosw *r, const double *y, const double *y2, double *w)
{
    size_t i;
    for (i = 0; i < r->n; ++i) {
        double a = fabs(y[i]);
        if (y2 && fabs(y2[i]) > a) a = fabs(y2[i]);
        w[i] = 1.0 / (r->rtol * a + r->atol_v[i]);
    }
}

static double wrms(const double *v, const double *w, size_t n)
{
    double s = 0.0;
    size_t i;
    for (i = 0; i < n; ++i) {
        const double e = v[i] * w[i];
        s += e * e;
    }
    return sqrt(s / (double)n);
}

double rosw_dq_floor(double h, size_t n, double fnorm)
{
    return fnorm != 0.0 ? 1000.0 * fabs(h) * DBL_EPSILON * (double)n * fnorm : 1.0;
}

double rosw_dq_increment(double y, double w, double floor)
{
    const double inc = sqrt(DBL_EPSILON) * fabs(y);
    return floor / w > inc ? floor / w : inc;
}

int rosw_jacobian(Rosw *r, RoswRhs f, void *user, double t, const double *y, const double *f0,
                  double h, double dt_max)
{
    const size_t n = r->n;
    const double srur = sqrt(DBL_EPSILON);
    double min_inc, dt;
    size_t i, j;
    if (h == 0.0) h = r->h_next;
    weights(r, y, NULL, r->wt);
    min_inc = rosw_dq_floor(h, n, wrms(f0, r->wt, n));
    memcpy(r->ystage, y, n * sizeof(double));
    for (j = 0; j < n; ++j) {
        const double inc = rosw_dq_increment(y[j], r->wt[j], min_inc);
        r->ystage[j] = y[j] + inc;
        r->n_rhs++;
        if (f(t, r->ystage, r->fstage, user) < 0) return -1;
        r->ystage[j] = y[j];
        for (i = 0; i < n; ++i) r->Jcol[j][i] = (r->fstage[i] - f0[i]) / inc;
    }
    dt = srur * (fabs(t) > fabs(h) ? fabs(t) : fabs(h));
    if (dt == 0.0) dt = srur;
    if (dt_max > 0.0 && dt > dt_max) dt = dt_max;
    r->n_rhs++;
    if (f(t + dt, y, r->fstage, user) < 0) return -1;
    for (i = 0; i < n; ++i) r->ft[i] = (r->fstage[i] - f0[i]) / dt;
    r->jac_valid = 1;
    r->jac_age = 0;
    r->W_h = 0.0;
    r->n_jac++;
    return 0;
}

/*
 * LU factors of W = I - h gamma J with partial pivoting (when h changed since the last
 * factorisation), W row-major: the systems here are small (the states of a few FMUs), where
 * a plain loop over contiguous rows is several times faster than a general dense solver
 * (SUNDIALS' SUNDlsMat_denseGETRF/GETRS took 18 % of thesis.admittance_constant's run).
 */
static int factor(Rosw *r, double h)
{
    const size_t n = r->n;
    const double c = -h * r->tab.gamma;
    double *W = r->W;
    size_t i, j, k;
    if (r->W_h == h) return 0;
    for (i = 0; i < n; ++i) {
        for (j = 0; j < n; ++j) W[i * n + j] = c * r->Jcol[j][i];
        W[i * n + i] += 1.0;
    }
    r->n_lu++;
    for (k = 0; k < n; ++k) {
        size_t p = k;
        double big = fabs(W[k * n + k]);
        for (i = k + 1; i < n; ++i)
            if (fabs(W[i * n + k]) > big) {
                big = fabs(W[i * n + k]);
                p = i;
            }
        r->piv[k] = p;
        if (!(big > 0.0)) {
            r->W_h = 0.0;
            return -1;                /* singular: the caller shrinks the step */
        }
        if (p != k)
            for (j = 0; j < n; ++j) {
                const double tmp = W[k * n + j];
                W[k * n + j] = W[p * n + j];
                W[p * n + j] = tmp;
            }
        {
            const double inv = 1.0 / W[k * n + k];
            for (i = k + 1; i < n; ++i) {
                const double l = W[i * n + k] * inv;
                W[i * n + k] = l;
                if (l != 0.0)
                    for (j = k + 1; j < n; ++j) W[i * n + j] -= l * W[k * n + j];
            }
            W[k * n + k] = inv;       /* U's diagonal is kept inverted: solve multiplies */
        }
    }
    r->W_h = h;
    return 0;
}

/* Solve W x = b in place with the factors of factor() (L unit lower, U with its diagonal
   stored as reciprocals: no division in the substitution). */
static void solve(const Rosw *r, double *b)
{
    const size_t n = r->n;
    const double *W = r->W;
    size_t i, j, k;
    for (k = 0; k < n; ++k) {
        const size_t p = r->piv[k];
        if (p != k) {
            const double tmp = b[k];
            b[k] = b[p];
            b[p] = tmp;
        }
    }
    for (i = 1; i < n; ++i) {
        double s = b[i];
        for (j = 0; j < i; ++j) s -= W[i * n + j] * b[j];
        b[i] = s;
    }
    for (i = n; i-- > 0;) {
        double s = b[i];
        for (j = i + 1; j < n; ++j) s -= W[i * n + j] * b[j];
        b[i] = s * W[i * n + i];
    }
}

/* J v into out (n) */
static void jac_times(const Rosw *r, const double *v, double *out)
{
    const size_t n = r->n;
    size_t i, c;
    memset(out, 0, n * sizeof(double));
    for (c = 0; c < n; ++c) {
        const double vc = v[c];
        const double *col = r->Jcol[c];
        if (vc != 0.0)
            for (i = 0; i < n; ++i) out[i] += col[i] * vc;
    }
}

static int attempt_ode23s(Rosw *r, RoswRhs f, void *user, double t, const double *y,
                          const double *f0, double h, double *err_norm)
{
    const size_t n = r->n;
    const double d = r->tab.gamma;
    double *k1 = r->k[0], *k2 = r->k[1], *k3 = r->k[2], *f1 = r->k[3];
    size_t i;
    *err_norm = INFINITY;
    if (factor(r, h)) return 0;
    for (i = 0; i < n; ++i) k1[i] = f0[i] + h * d * r->ft[i];
    solve(r, k1);
    for (i = 0; i < n; ++i) r->ystage[i] = y[i] + 0.5 * h * k1[i];
    r->n_rhs++;
    if (f(t + 0.5 * h, r->ystage, f1, user) < 0) return -1;
    for (i = 0; i < n; ++i) k2[i] = f1[i] - k1[i];
    solve(r, k2);
    for (i = 0; i < n; ++i) {
        k2[i] += k1[i];
        r->ynew[i] = y[i] + h * k2[i];
        if (!isfinite(r->ynew[i])) return 0;
    }
    r->n_rhs++;
    if (f(t + h, r->ynew, r->fstage, user) < 0) return -1;
    for (i = 0; i < n; ++i)
        k3[i] = r->fstage[i] - ROS23_E32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i]) +
                h * d * r->ft[i];
    solve(r, k3);
    for (i = 0; i < n; ++i) r->err[i] = h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i]);
    weights(r, y, r->ynew, r->wt);
    *err_norm = wrms(r->err, r->wt, n);
    if (!isfinite(*err_norm)) *err_norm = INFINITY;
    return 0;
}

int rosw_attempt(Rosw *r, RoswRhs f, void *user, double t, const double *y, const double *f0,
                 double h, double *err_norm)
{
    const size_t n = r->n;
    const RoswTableau *tb = &r->tab;
    size_t s, i, j;
    if (tb->kind == ROSW_KIND_ODE23S) return attempt_ode23s(r, f, user, t, y, f0, h, err_norm);
    *err_norm = INFINITY;
    if (factor(r, h)) return 0;
    for (s = 0; s < ROSW_STAGES; ++s) {
        double *ks = r->k[s];
        const double *fs = f0;
        if (s > 0) {
            memcpy(r->ystage, y, n * sizeof(double));
            for (j = 0; j < s; ++j) {
                const double a = tb->alpha[s][j];
                if (a != 0.0)
                    for (i = 0; i < n; ++i) r->ystage[i] += a * r->k[j][i];
            }
            r->n_rhs++;
            if (f(t + tb->a[s] * h, r->ystage, r->fstage, user) < 0) return -1;
            fs = r->fstage;
        }
        /* right-hand side h f + h J sum_j gamma_sj k_j + h^2 g_s f_t */
        memset(r->acc, 0, n * sizeof(double));
        for (j = 0; j < s; ++j) {
            const double gsj = tb->gam[s][j];
            if (gsj != 0.0)
                for (i = 0; i < n; ++i) r->acc[i] += gsj * r->k[j][i];
        }
        for (i = 0; i < n; ++i) ks[i] = h * fs[i] + h * h * tb->g[s] * r->ft[i];
        if (s > 0) {
            jac_times(r, r->acc, r->err);             /* err: scratch here */
            for (i = 0; i < n; ++i) ks[i] += h * r->err[i];
        }
        solve(r, ks);
        for (i = 0; i < n; ++i)
            if (!isfinite(ks[i])) return 0;          /* *err_norm stays INFINITY */
    }
    for (i = 0; i < n; ++i) {
        double yn = y[i], e = 0.0;
        for (s = 0; s < ROSW_STAGES; ++s) {
            yn += tb->b[s] * r->k[s][i];
            e += (tb->b[s] - tb->bhat[s]) * r->k[s][i];
        }
        r->ynew[i] = yn;
        r->err[i] = e;
    }
    weights(r, y, r->ynew, r->wt);
    *err_norm = wrms(r->err, r->wt, n);
    if (!isfinite(*err_norm)) *err_norm = INFINITY;
    return 0;
}

int rosw_dense(const Rosw *r, const double *y0, double h, double s, double *out)
{
    const double d = r->tab.gamma;
    const double p1 = s * (1.0 - s) / (1.0 - 2.0 * d), p2 = s * (s - 2.0 * d) / (1.0 - 2.0 * d);
    size_t i;
    if (r->tab.kind != ROSW_KIND_ODE23S) return -1;
    for (i = 0; i < r->n; ++i) out[i] = y0[i] + h * (p1 * r->k[0][i] + p2 * r->k[1][i]);
    return 0;
}

/* Initial step (Hairer, Norsett & Wanner, Solving ODEs I, II.4, first part of the
   algorithm): 0.01 ||y|| / ||f|| in the error weights. */
static double initial_step(Rosw *r, const double *y, const double *f0)
{
    double d0, d1;
    weights(r, y, NULL, r->wt);
    d0 = wrms(y, r->wt, r->n);
    d1 = wrms(f0, r->wt, r->n);
    return (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
}

int rosw_step(Rosw *r, RoswRhs f, void *user, double t, double *y, const double *f0,
              double h_limit, double *h_taken)
{
    const double expo = 1.0 / (double)(r->tab.order_embedded + 1);
    const double h_min = 16.0 * DBL_EPSILON * (fabs(t) > 1.0 ? fabs(t) : 1.0);
    double h = r->h_next > 0.0 ? r->h_next : initial_step(r, y, f0);
    int rejects = 0, fresh_tried = 0;
    if (r->h_max > 0.0 && h > r->h_max) h = r->h_max;
    for (;;) {
        double err, fac, hs = h;
        if (hs >= h_limit * (1.0 - 1e-12)) {
            hs = h_limit;
        } else if (hs > 0.5 * h_limit) {
            hs = 0.5 * h_limit;       /* two even steps instead of a long and a sliver */
        }
        if (!r->jac_valid || r->jac_age >= r->jac_max_age) {
            if (rosw_jacobian(r, f, user, t, y, f0, hs, h_limit) < 0) {
                snprintf(r->error, sizeof r->error,
                         "the right-hand side failed at t = %.9g (Jacobian)", t);
                return -1;
            }
            fresh_tried = 1;
        }
        if (rosw_attempt(r, f, user, t, y, f0, hs, &err) < 0) {
            snprintf(r->error, sizeof r->error, "the right-hand side failed near t = %.9g", t);
            return -1;
        }
        if (err <= 1.0) {
            memcpy(y, r->ynew, r->n * sizeof(double));
            fac = err > 0.0 ? SAFETY * pow(err, -expo) : FAC_MAX;
            if (fac > FAC_MAX) fac = FAC_MAX;
            if (fac < FAC_MIN) fac = FAC_MIN;
            if (rejects && fac > 1.0) fac = 1.0;    /* no growth right after a rejection */
            /* a step cut short by the stop that would have grown says nothing against
               the size proposed before it */
            r->h_next = hs * fac;
            if (hs < h && fac >= 1.0 && r->h_next < h) r->h_next = h;
            if (r->h_max > 0.0 && r->h_next > r->h_max) r->h_next = r->h_max;
            r->jac_age++;
            r->n_steps++;
            *h_taken = hs;
            return 0;
        }
        r->n_rejected++;
        rejects++;
        if (!fresh_tried && r->jac_age > 0) {
            /* an old Jacobian may be the reason: remake it at (t, y), same step once more */
            r->jac_valid = 0;
            fresh_tried = 1;
            continue;
        }
        fac = isfinite(err) ? SAFETY * pow(err, -expo) : FAC_MIN;
        if (fac < FAC_MIN) fac = FAC_MIN;
        if (fac > 0.9) fac = 0.9;
        h = hs * fac;
        if (h < h_min || rejects > MAX_REJECTS) {
            snprintf(r->error, sizeof r->error,
                     "step size %.3g at t = %.9g below the round-off limit or %d rejected "
                     "steps in a row (error norm %.3g): the system is too stiff or not "
                     "smooth here", h, t, rejects, err);
            return -1;
        }
    }
}
