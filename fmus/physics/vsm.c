/*
 * vsm.c - VSM torque/stiffness variants (see vsm.h).  C99, pure functions.
 *
 * Geometric model, derivation (thesis Eqs. 3.3-3.7, checked against Appendix A):
 *   x1 = L13/2 - l1 sin(t),  y1 = l3 - l1 cos(t),  L1 = sqrt(x1^2 + y1^2)     (3.4, 3.5)
 *   x3 = L13/2 + l1 sin(t),  y3 = l3 - l1 cos(t),  L3 = sqrt(x3^2 + y3^2)
 *   dL1/dt = (x1 x1' + y1 y1') / L1 = X3 / L1,  X3 = l1 l3 sin(t) - L13 l1 cos(t) / 2
 *   dL3/dt = (x3 x3' + y3 y3') / L3 = X4 / L3,  X4 = l1 l3 sin(t) + L13 l1 cos(t) / 2
 *   J  = dP/dt = X3/L1 + X4/L3 = X1 X3 + X2 X4 with X1 = 1/L1, X2 = 1/L3   (A.1, A.2)
 *   J' = X3'/L1 - X3^2/L1^3 + X4'/L3 - X4^2/L3^3,
 *        X3' = l1 l3 cos(t) + L13 l1 sin(t) / 2,  X4' = l1 l3 cos(t) - L13 l1 sin(t) / 2
 * X3, X4, X3', X4' agree with Appendix A.2/A.4.  Appendix A.4's X1' = X3 / X1 and
 * X2' = X4 / X2 are the derivatives of L1 and L3 (X1, X2 read as the square roots), not
 * of X1 = 1/L1 and X2 = 1/L3 as A.3 uses them; the correct factors are
 * d(1/L1)/dt = -X3 / L1^3 and d(1/L3)/dt = -X4 / L3^3, used here.
 * At t = 0: L1 = L3, X4 = -X3, so J(0) = 0 and K_vsm(0) = N F0 J'(0) (Eq. 3.9).
 */
#include "vsm.h"

#include <math.h>
#include <stdio.h>

#define VSM_TWO_PI 6.283185307179586476925286766559

/* ---- (a) polynomial --------------------------------------------------------------- */

double vsm_poly_torque(const VsmPolyParams *p, double theta_d)
{
    /* Eq. 3.10 (Horner) */
    return ((p->c3 * theta_d + p->c2) * theta_d + p->c1) * theta_d + p->c0;
}

double vsm_poly_stiffness(const VsmPolyParams *p, double theta_d)
{
    /* Eq. 3.11: derivative of Eq. 3.10 (45.39 = 3 * 15.13, 4.638e-16 = 2 * 2.319e-16) */
    return (3.0 * p->c3 * theta_d + 2.0 * p->c2) * theta_d + p->c1;
}

/* ---- (b) geometric ---------------------------------------------------------------- */

typedef struct {
    double len12, len23;   /* L1, L3 */
    double x3, x4;         /* X3, X4 (Appendix A.2) */
    double dx3, dx4;       /* X3', X4' (Appendix A.4) */
} GeomTerms;

static GeomTerms geom_terms(const VsmGeomParams *p, double t)
{
    GeomTerms g;
    const double s = sin(t), c = cos(t);
    const double half = 0.5 * p->l13;
    const double x1 = half - p->l1 * s, y1 = p->l3 - p->l1 * c;   /* Eq. 3.5 */
    const double x3 = half + p->l1 * s, y3 = y1;
    g.len12 = sqrt(x1 * x1 + y1 * y1);                             /* Eq. 3.4 */
    g.len23 = sqrt(x3 * x3 + y3 * y3);
    g.x3 = p->l1 * p->l3 * s - half * p->l1 * c;
    g.x4 = p->l1 * p->l3 * s + half * p->l1 * c;
    g.dx3 = p->l1 * p->l3 * c + half * p->l1 * s;
    g.dx4 = p->l1 * p->l3 * c - half * p->l1 * s;
    return g;
}

void vsm_geom_segments(const VsmGeomParams *p, double theta_d, double *len12, double *len23)
{
    const GeomTerms g = geom_terms(p, theta_d);
    *len12 = g.len12;
    *len23 = g.len23;
}

double vsm_geom_band_length(const VsmGeomParams *p, double theta_d)
{
    const GeomTerms g = geom_terms(p, theta_d);
    /* Eq. 3.3 with alpha + beta + rho = 2 pi */
    return p->l13 + g.len12 + g.len23 + p->r_pulley * VSM_TWO_PI;
}

double vsm_geom_elongation(const VsmGeomParams *p, double theta_d)
{
    const GeomTerms g = geom_terms(p, theta_d);
    const GeomTerms g0 = geom_terms(p, 0.0);
    /* P_i - P_0 with P_0 = P(0): the constant terms of Eq. 3.3 cancel */
    return (g.len12 - g0.len12) + (g.len23 - g0.len23);
}

double vsm_geom_jacobian(const VsmGeomParams *p, double theta_d)
{
    const GeomTerms g = geom_terms(p, theta_d);
    return g.x3 / g.len12 + g.x4 / g.len23;
}

double vsm_geom_jacobian_derivative(const VsmGeomParams *p, double theta_d)
{
    const GeomTerms g = geom_terms(p, theta_d);
    const double l1c = g.len12 * g.len12 * g.len12, l3c = g.len23 * g.len23 * g.len23;
    return g.dx3 / g.len12 - g.x3 * g.x3 / l1c + g.dx4 / g.len23 - g.x4 * g.x4 / l3c;
}

double vsm_geom_torque(const VsmGeomParams *p, double theta_d)
{
    const double dp = vsm_geom_elongation(p, theta_d);
    const double j = vsm_geom_jacobian(p, theta_d);
    /* Eq. 3.8: tau = k_s dP J N + F0 J N */
    return (double)p->n_sections * (p->k_s * dp + p->f0) * j;
}

double vsm_geom_stiffness(const VsmGeomParams *p, double theta_d)
{
    const double dp = vsm_geom_elongation(p, theta_d);
    const double j = vsm_geom_jacobian(p, theta_d);
    const double dj = vsm_geom_jacobian_derivative(p, theta_d);
    const double n = (double)p->n_sections;
    /* Eq. 3.9 */
    return p->k_s * n * (j * j + dp * dj) + p->f0 * dj * n;
}

double vsm_geom_min_centre_distance(const VsmGeomParams *p)
{
    /* pulley 1 (and 3) centre lies at distance D from the flange centre; pulley 2 moves on
       a circle of radius l1 around it, so the closest approach over all angles is |D - l1| */
    const double half = 0.5 * p->l13;
    const double dist = sqrt(half * half + p->l3 * p->l3);
    return fabs(dist - p->l1);
}

/* ---- (c) magnetic ----------------------------------------------------------------- */

double vsm_mag_tau_max(const VsmMagParams *p, double delta)
{
    const double r = p->gap_a / (p->gap_a + delta);
    return p->tau_max_a * r * r * r;   /* Eq. 9 with K = tau_max_a A^3 */
}

double vsm_mag_equiv_deflection(const VsmMagParams *p, double phi)
{
    return (double)p->n_poles * phi / (VSM_TWO_PI * p->full_pitch);   /* Eq. 8 */
}

int vsm_mag_pole_index(const VsmMagParams *p, double phi)
{
    const double k = floor(0.5 * (vsm_mag_equiv_deflection(p, phi) + 1.0));
    /* keep within int range for absurd inputs */
    if (k > 1.0e9) return 1000000000;
    if (k < -1.0e9) return -1000000000;
    return (int)k;
}

double vsm_mag_local_deflection(const VsmMagParams *p, double phi, int k)
{
    return vsm_mag_equiv_deflection(p, phi) - 2.0 * (double)k;
}

VsmOut vsm_mag_eval(const VsmMagParams *p, double delta, double phi, int k)
{
    VsmOut out;
    const double x = vsm_mag_local_deflection(p, phi, k);
    const double tmax = vsm_mag_tau_max(p, delta);
    const double tbar = ((p->a * x + p->b) * x + p->c) * x + p->d;              /* Eq. 7 */
    const double sbar = (3.0 * p->a * x + 2.0 * p->b) * x + p->c;
    out.tau = tbar * tmax;                                                      /* Eq. 6 */
    out.k = tmax * sbar * (double)p->n_poles / (VSM_TWO_PI * p->full_pitch);   /* Eq. 11 */
    return out;
}

double vsm_mag_slip_indicator(const VsmMagParams *p, double phi, int k)
{
    const double x = vsm_mag_local_deflection(p, phi, k);
    const double edge = 1.0 + VSM_MAG_SLIP_HYSTERESIS;
    return edge * edge - x * x;
}

int vsm_mag_slip_update(const VsmMagParams *p, double phi, int k)
{
    const double x = vsm_mag_local_deflection(p, phi, k);
    return (x > 1.0 || x < -1.0) ? vsm_mag_pole_index(p, phi) : k;
}

/* ---- dispatch --------------------------------------------------------------------- */

VsmOut vsm_eval(const VsmParams *p, double theta_d, int pole_index)
{
    VsmOut out;
    switch (p->type) {
    case VSM_TYPE_GEOMETRIC:
        out.tau = vsm_geom_torque(&p->geom, theta_d);
        out.k = vsm_geom_stiffness(&p->geom, theta_d);
        break;
    case VSM_TYPE_MAGNETIC:
        out = vsm_mag_eval(&p->mag, p->gap_delta, theta_d, pole_index);
        break;
    case VSM_TYPE_POLYNOMIAL:
    default:
        out.tau = vsm_poly_torque(&p->poly, theta_d);
        out.k = vsm_poly_stiffness(&p->poly, theta_d);
        break;
    }
    return out;
}

static int fail(char *msg, size_t len, const char *text)
{
    if (msg != NULL && len > 0) {
        snprintf(msg, len, "%s", text);
    }
    return 1;
}

int vsm_validate(const VsmParams *p, char *msg, size_t len)
{
    if (p->type < VSM_TYPE_POLYNOMIAL || p->type > VSM_TYPE_MAGNETIC) {
        return fail(msg, len, "vsm_type must be 1 (polynomial), 2 (geometric) or 3 (magnetic)");
    }
    if (p->type == VSM_TYPE_POLYNOMIAL) {
        if (!isfinite(p->poly.c3) || !isfinite(p->poly.c2) || !isfinite(p->poly.c1)
            || !isfinite(p->poly.c0)) {
            return fail(msg, len, "poly_c0..poly_c3 must be finite (Eq. 3.10)");
        }
    } else if (p->type == VSM_TYPE_GEOMETRIC) {
        const VsmGeomParams *g = &p->geom;
        if (g->n_sections < 1) return fail(msg, len, "N_sections must be >= 1 (Eq. 3.1)");
        if (!(g->k_s >= 0.0)) return fail(msg, len, "k_s must be >= 0 (band stiffness, Eq. 3.2)");
        if (!(g->f0 >= 0.0)) return fail(msg, len, "F0 must be >= 0 (band pretension, Eq. 3.2)");
        if (!(g->l13 > 0.0)) return fail(msg, len, "L13 must be > 0 (Eq. 3.5)");
        if (!(g->l1 > 0.0)) return fail(msg, len, "l1 must be > 0 (Eq. 3.5)");
        if (!(g->l3 > 0.0)) return fail(msg, len, "l3 must be > 0 (Eq. 3.5)");
        if (!(g->r_pulley >= 0.0)) return fail(msg, len, "R_pulley must be >= 0 (Eq. 3.3)");
        if (!(vsm_geom_min_centre_distance(g) > 2.0 * g->r_pulley)) {
            return fail(msg, len,
                        "l1: geometry does not close - the output pulley circle (radius l1) "
                        "comes within 2 R_pulley of pulleys 1/3 (|sqrt((L13/2)^2 + l3^2) - l1| "
                        "must exceed 2 R_pulley, Eqs. 3.4/3.5)");
        }
    } else {
        const VsmMagParams *m = &p->mag;
        if (m->n_poles < 2 || (m->n_poles % 2) != 0) {
            return fail(msg, len, "mag_n_poles must be an even number >= 2 (Eq. 8, pole pairs)");
        }
        if (!(m->full_pitch > 0.0 && m->full_pitch <= 1.0)) {
            return fail(msg, len, "mag_full_pitch must be in (0, 1] (100 % deflection in pole pitches 2 pi/n, Eq. 8)");
        }
        if (!(m->tau_max_a > 0.0)) return fail(msg, len, "mag_tau_max_a must be > 0 (Eq. 9)");
        if (!(m->gap_a > 0.0)) return fail(msg, len, "mag_gap_A must be > 0 (air gap, Eq. 9)");
        if (!(p->gap_delta >= 0.0) || !isfinite(p->gap_delta)) {
            return fail(msg, len, "mag_gap_delta must be >= 0 (additional air gap, Eq. 9)");
        }
        if (!isfinite(m->a) || !isfinite(m->b) || !isfinite(m->c) || !isfinite(m->d)) {
            return fail(msg, len, "mag_a..mag_d must be finite (Eq. 7)");
        }
    }
    return 0;
}
