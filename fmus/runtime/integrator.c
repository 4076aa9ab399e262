/*
 * integrator.c - Dormand-Prince 5(4) (the explicit Runge-Kutta pair of
 * J. R. Dormand and P. J. Prince, 1980) with local extrapolation (the 5th
 * order solution is propagated), first-same-as-last stage reuse, step size
 * control on a weighted RMS norm of the embedded error estimate, and the
 * 4th-order continuous extension given by Hairer, Norsett and Wanner
 * (Solving Ordinary Differential Equations I, section II.6) for dense output.
 */
#include "integrator.h"

#include <float.h>
#include <math.h>
#include <string.h>

/* Butcher tableau. */
static const double C2 = 1.0 / 5.0, C3 = 3.0 / 10.0, C4 = 4.0 / 5.0, C5 = 8.0 / 9.0;
static const double A21 = 1.0 / 5.0;
static const double A31 = 3.0 / 40.0, A32 = 9.0 / 40.0;
static const double A41 = 44.0 / 45.0, A42 = -56.0 / 15.0, A43 = 32.0 / 9.0;
static const double A51 = 19372.0 / 6561.0, A52 = -25360.0 / 2187.0, A53 = 64448.0 / 6561.0,
                    A54 = -212.0 / 729.0;
static const double A61 = 9017.0 / 3168.0, A62 = -355.0 / 33.0, A63 = 46732.0 / 5247.0,
                    A64 = 49.0 / 176.0, A65 = -5103.0 / 18656.0;
/* 5th-order weights (= row 7 of the tableau, hence FSAL). */
static const double B1 = 35.0 / 384.0, B3 = 500.0 / 1113.0, B4 = 125.0 / 192.0,
                    B5 = -2187.0 / 6784.0, B6 = 11.0 / 84.0;
/* Difference between the 5th- and the 4th-order weights (error estimate). */
static const double E1 = 71.0 / 57600.0, E3 = -71.0 / 16695.0, E4 = 71.0 / 1920.0,
                    E5 = -17253.0 / 339200.0, E6 = 22.0 / 525.0, E7 = -1.0 / 40.0;
/* Continuous extension. */
static const double D1 = -12715105075.0 / 11282082432.0, D3 = 87487479700.0 / 32700410799.0,
                    D4 = -10690763975.0 / 1880347072.0, D5 = 701980252875.0 / 199316789632.0,
                    D6 = -1453857185.0 / 822651844.0, D7 = 69997945.0 / 29380423.0;

/* Step size controller: safety factor, bounds of the change per step. */
static const double SAFETY = 0.9, FAC_MIN = 0.2, FAC_MAX = 5.0;

int dopri5_init(Dopri5 *s, size_t n, void *(*calloc_fn)(size_t, size_t))
{
    size_t len = n > 0 ? n : 1, j;
    memset(s, 0, sizeof *s);
    s->n = n;
    s->block = (double *)calloc_fn(15 * len, sizeof(double));
    if (!s->block) return 1;
    for (j = 0; j < 7; j++) s->k[j] = s->block + j * len;
    s->y0 = s->block + 7 * len;
    s->y1 = s->block + 8 * len;
    s->ytmp = s->block + 9 * len;
    for (j = 0; j < 5; j++) s->dense[j] = s->block + (10 + j) * len;
    return 0;
}

void dopri5_free(Dopri5 *s, void (*free_fn)(void *))
{
    if (s->block) free_fn(s->block);
    s->block = NULL;
}

int dopri5_start(Dopri5 *s, Dopri5Rhs f, void *ctx, double t, const double *x)
{
    if (s->n > 0) memcpy(s->y0, x, s->n * sizeof(double));
    s->t0 = s->t1 = t;
    s->dense_ready = false;
    s->n_rhs++;
    return f(ctx, t, s->y0, s->k[0]);
}

static double weighted_rms(const double *v, const double *a, const double *b, size_t n,
                           double rtol, double atol, const double *atol_scale)
{
    double sum = 0.0;
    size_t i;
    if (n == 0) return 0.0;
    for (i = 0; i < n; i++) {
        double sc = atol * (atol_scale ? atol_scale[i] : 1.0)
                    + rtol * fmax(fabs(a[i]), b ? fabs(b[i]) : 0.0);
        double q = v[i] / sc;
        sum += q * q;
    }
    return sqrt(sum / (double)n);
}

double dopri5_initial_step(const Dopri5 *s, double rtol, double atol, double max_step)
{
    double d0 = weighted_rms(s->y0, s->y0, NULL, s->n, rtol, atol, s->atol_scale);
    double d1 = weighted_rms(s->k[0], s->y0, NULL, s->n, rtol, atol, s->atol_scale);
    double h = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    if (s->n == 0) h = max_step;
    return fmin(h, max_step);
}

int dopri5_step(Dopri5 *s, Dopri5Rhs f, void *ctx, double t0, double t_end,
                double rtol, double atol, double max_step, double h_min,
                double *h, double *h_next)
{
    const size_t n = s->n;
    double **k = s->k;
    double *y0 = s->y0, *y1 = s->y1, *yt = s->ytmp;
    double hs = fmin(*h, max_step);
    int rhs_failures = 0;
    size_t i;

    for (;;) {
        double remaining = t_end - t0, err, fac, t1;
        bool last = false;
        int bad = 0;
        if (hs >= remaining * (1.0 - 1e-10)) {
            hs = remaining;
            last = true;
        }
        if (hs < h_min && !last) return 1;
        t1 = last ? t_end : t0 + hs;

        for (i = 0; i < n; i++) yt[i] = y0[i] + hs * A21 * k[0][i];
        bad |= f(ctx, t0 + C2 * hs, yt, k[1]);
        for (i = 0; i < n; i++) yt[i] = y0[i] + hs * (A31 * k[0][i] + A32 * k[1][i]);
        bad |= f(ctx, t0 + C3 * hs, yt, k[2]);
        for (i = 0; i < n; i++)
            yt[i] = y0[i] + hs * (A41 * k[0][i] + A42 * k[1][i] + A43 * k[2][i]);
        bad |= f(ctx, t0 + C4 * hs, yt, k[3]);
        for (i = 0; i < n; i++)
            yt[i] = y0[i] + hs * (A51 * k[0][i] + A52 * k[1][i] + A53 * k[2][i] + A54 * k[3][i]);
        bad |= f(ctx, t0 + C5 * hs, yt, k[4]);
        for (i = 0; i < n; i++)
            yt[i] = y0[i] + hs * (A61 * k[0][i] + A62 * k[1][i] + A63 * k[2][i] +
                                  A64 * k[3][i] + A65 * k[4][i]);
        bad |= f(ctx, t1, yt, k[5]);
        for (i = 0; i < n; i++)
            y1[i] = y0[i] + hs * (B1 * k[0][i] + B3 * k[2][i] + B4 * k[3][i] +
                                  B5 * k[4][i] + B6 * k[5][i]);
        bad |= f(ctx, t1, y1, k[6]);
        s->n_rhs += 6;

        if (bad) {
            err = INFINITY;
            if (++rhs_failures > 50) return 2;
        } else {
            /* error estimate, stored in yt */
            for (i = 0; i < n; i++)
                yt[i] = hs * (E1 * k[0][i] + E3 * k[2][i] + E4 * k[3][i] + E5 * k[4][i] +
                              E6 * k[5][i] + E7 * k[6][i]);
            err = weighted_rms(yt, y0, y1, n, rtol, atol, s->atol_scale);
            for (i = 0; i < n; i++)
                if (!isfinite(y1[i])) err = INFINITY;
        }

        if (err <= 1.0) {
            fac = err > 0.0 ? SAFETY * pow(err, -0.2) : FAC_MAX;
            fac = fmin(FAC_MAX, fmax(FAC_MIN, fac));
            /* a step truncated to hit t_end says little about the step size */
            *h_next = fmin(max_step, last && hs < *h ? fmax(*h, hs * fac) : hs * fac);
            *h = hs;
            s->t0 = t0;
            s->t1 = t1;
            s->dense_ready = false;
            s->n_accepted++;
            return 0;
        }
        s->n_rejected++;
        fac = isfinite(err) ? fmax(FAC_MIN, SAFETY * pow(err, -0.2)) : 0.25;
        hs *= fmin(fac, 0.9);
        if (hs < h_min) return 1;
    }
}

void dopri5_advance(Dopri5 *s)
{
    double *tmp = s->k[0];
    double *ty = s->y0;
    s->k[0] = s->k[6];
    s->k[6] = tmp;
    s->y0 = s->y1;
    s->y1 = ty;
    s->t0 = s->t1;
    s->dense_ready = false;
}

static void dense_prepare(Dopri5 *s)
{
    const size_t n = s->n;
    const double h = s->t1 - s->t0;
    double **k = s->k, **d = s->dense;
    size_t i;
    for (i = 0; i < n; i++) {
        double dy = s->y1[i] - s->y0[i];
        double bspl = h * k[0][i] - dy;
        d[0][i] = s->y0[i];
        d[1][i] = dy;
        d[2][i] = bspl;
        d[3][i] = dy - h * k[6][i] - bspl;
        d[4][i] = h * (D1 * k[0][i] + D3 * k[2][i] + D4 * k[3][i] + D5 * k[4][i] +
                       D6 * k[5][i] + D7 * k[6][i]);
    }
    s->dense_ready = true;
}

void dopri5_dense(Dopri5 *s, double t, double *out)
{
    const size_t n = s->n;
    const double h = s->t1 - s->t0;
    double th, th1;
    size_t i;
    if (!s->dense_ready) dense_prepare(s);
    if (t <= s->t0 || h <= 0.0) {
        for (i = 0; i < n; i++) out[i] = s->y0[i];
        return;
    }
    if (t >= s->t1) {
        for (i = 0; i < n; i++) out[i] = s->y1[i];
        return;
    }
    th = (t - s->t0) / h;
    th1 = 1.0 - th;
    for (i = 0; i < n; i++) {
        double *const *d = s->dense;
        out[i] = d[0][i] + th * (d[1][i] + th1 * (d[2][i] + th * (d[3][i] + th1 * d[4][i])));
    }
}
