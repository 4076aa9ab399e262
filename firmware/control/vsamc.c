/* vsamc.c - see vsamc.h (VSA-MC Eqs. 6-11, 13-38). */
#include "vsamc.h"

#include <math.h>

#include "ctl_common.h"

float vsamc_compute_gap(const vsamc_coupler *c, float sigma)
{
    return ctl_clamp_float(sigma / c->r_sigma, 0.0f, c->delta_max);
}

float vsamc_compute_tau_max(const vsamc_coupler *c, float sigma)
{
    const float r = c->gap_A / (c->gap_A + vsamc_compute_gap(c, sigma));
    return c->tau_max_A * r * r * r;
}

void vsamc_eval_elastic(const vsamc_coupler *c, float phi, float sigma, vsamc_elastic *out)
{
    const float scale = c->n_poles / (2.0f * CTL_PI);
    const float pb = scale * phi;
    const float raw_gap = sigma / c->r_sigma;
    const float delta = ctl_clamp_float(raw_gap, 0.0f, c->delta_max);
    const float r = c->gap_A / (c->gap_A + delta);
    const float tmax = c->tau_max_A * r * r * r;
    const float tbar = ((c->a * pb + c->b) * pb + c->c) * pb + c->d;
    out->phi_bar = pb;
    out->K = tmax * tbar;
    out->psi = tmax * ((3.0f * c->a * pb + 2.0f * c->b) * pb + c->c) * scale;
    if (raw_gap > 0.0f && raw_gap < c->delta_max) {
        /* d tau_max / d Delta = -3 tau_max / (A + Delta); d Delta / d sigma = 1 / r_sigma */
        out->dK_dsigma = -3.0f * tmax / (c->gap_A + delta) / c->r_sigma * tbar;
    } else {
        out->dK_dsigma = 0.0f;
    }
}

float vsamc_eval_stiffness0(const vsamc_coupler *c, float sigma)
{
    return vsamc_compute_tau_max(c, sigma) * c->c * c->n_poles / (2.0f * CTL_PI);
}

int32_t vsamc_invert_elastic(const vsamc_coupler *c, float tau, float sigma, float *phi)
{
    const float scale = c->n_poles / (2.0f * CTL_PI);
    const float tmax = vsamc_compute_tau_max(c, sigma);
    const float target = tau / tmax;
    float lo, hi, x;
    int32_t it;

    /* A torque the coupler cannot reach inside VSAMC_PHI_BAR_SAT saturates there, not at
     * the 100 % edge: psi = dK/dphi vanishes at the edge (the torque maximum, Eq. 11 with
     * 3a + 2b + c = 0), and the ESP law divides by psi at phi2 (derivative of Eq. 14), so a
     * demand beyond the range would make eta' non-finite and latch the controller off. */
    {
        const float x_sat = VSAMC_PHI_BAR_SAT;
        const float t_sat_hi = ((c->a * x_sat + c->b) * x_sat + c->c) * x_sat + c->d;
        const float t_sat_lo = ((-c->a * x_sat + c->b) * x_sat - c->c) * x_sat + c->d;
        if (target >= t_sat_hi) {
            *phi = x_sat / scale;
            return 1;
        }
        if (target <= t_sat_lo) {
            *phi = -x_sat / scale;
            return 1;
        }
        lo = -x_sat;
        hi = x_sat;
    }
    /* safeguarded Newton on tau_bar(x) - target, tau_bar increasing on [-1, 1] */
    x = (c->c != 0.0f) ? ctl_clamp_float((target - c->d) / c->c, lo, hi) : 0.0f;
    for (it = 0; it < 40; ++it) {
        const float f = ((c->a * x + c->b) * x + c->c) * x + c->d - target;
        const float df = (3.0f * c->a * x + 2.0f * c->b) * x + c->c;
        float xn;
        if (f > 0.0f) {
            hi = x;
        } else {
            lo = x;
        }
        xn = (df > 0.0f) ? x - f / df : 0.5f * (lo + hi);
        if (!(xn > lo && xn < hi)) {
            xn = 0.5f * (lo + hi);
        }
        if (fabsf(xn - x) <= 1e-7f * (1.0f + fabsf(x))) {
            x = xn;
            break;
        }
        x = xn;
    }
    *phi = x / scale;
    return 0;
}

void vsamc_compute_esp(const vsamc_coupler *c, const vsamc_esp_params *p, const vsamc_signals *s,
                       vsamc_esp_result *out)
{
    vsamc_elastic e1, e2;
    const float S = vsamc_eval_stiffness0(c, s->sigma);
    const float K_D = 2.0f * p->gamma_motor * sqrtf(p->B * (p->K_p + S)); /* Eq. 26 */
    const float D = 2.0f * p->gamma_link * sqrtf(p->M * S);               /* Eq. 27 */
    const float phi1 = s->theta - s->q;
    const float dphi1 = s->dtheta - s->dq;
    const float qbar = s->q - s->q_d;
    const float dqbar = s->dq - s->dq_d;
    const float n0 = p->M * s->ddq_d;                                      /* Eq. 22 */
    const float g = p->mgl * sinf(s->q);
    const float dg = p->mgl * cosf(s->q);
    float phi2, ratio, ubar;

    vsamc_eval_elastic(c, phi1, s->sigma, &e1);
    out->saturated = vsamc_invert_elastic(c, e1.K - g + D * dqbar - n0, s->sigma, &phi2); /* Eq. 14 */
    vsamc_eval_elastic(c, phi2, s->sigma, &e2);
    out->phi2 = phi2;
    out->psi1 = e1.psi;
    out->psi2 = e2.psi;
    out->eta = qbar + phi2;
    {
        /* derivative of Eq. 14; the link acceleration from the model (Eq. 12 without external
         * torque), the jerk terms (n1, d^2(D q)/dt^2) dropped */
        const float ddq_model = (e1.K - g) / p->M;
        out->deta = dqbar + (e1.psi * dphi1 + (e1.dK_dsigma - e2.dK_dsigma) * s->dsigma - dg * s->dq
                             + D * (ddq_model - s->ddq_d)) / e2.psi;
    }
    ratio = e2.psi / e1.psi;
    ubar = -p->K_p * out->eta - K_D * out->deta;                           /* Eq. 20 */
    out->tau_m = (g - D * dqbar + n0 + p->B * s->ddq_d)                   /* Eqs. 18/25 */
                 + (1.0f - ratio) * e2.K + ratio * ubar;                   /* Eq. 19 */
    out->K_D = K_D;
    out->D = D;
}

void vsamc_compute_espi(const vsamc_coupler *c, const vsamc_espi_params *p, const vsamc_signals *s,
                        vsamc_espi_result *out)
{
    const float Ke = vsamc_eval_stiffness0(c, s->sigma);  /* Eq. 34 */
    const float qbar = s->q - s->q_d;
    const float dqbar = s->dq - s->dq_d;
    const float g = p->mgl * sinf(s->q);
    const float dg = p->mgl * cosf(s->q);
    vsamc_elastic e1;
    float ddqbar;
    vsamc_eval_elastic(c, s->theta - s->q, s->sigma, &e1);
    ddqbar = (e1.K - g) / p->M - s->ddq_d; /* link acceleration error from the model (Eq. 12) */
    out->K_e = Ke;
    out->eta = s->theta - s->q_d + (p->K_D * dqbar + p->K_P * qbar - p->M * s->ddq_d - g) / Ke;
    out->deta = s->dtheta - s->dq_d + (p->K_D * ddqbar + p->K_P * dqbar - dg * s->dq) / Ke;
    out->tau_m = -p->D_eta * out->deta + (p->B + p->M) * s->ddq_d - p->K_D * dqbar - p->K_P * qbar + g
                 - p->B / Ke * p->K_P * ddqbar;
}

float vsamc_compute_stiffness_pd(const vsamc_coupler *c, const vsamc_stiffness_params *p, float S_d,
                                 float sigma, float dsigma, float *sigma_d, int32_t *limited)
{
    const float S0 = vsamc_eval_stiffness0(c, 0.0f);
    float delta_d;
    const float kp = p->B_sigma / (p->T * p->T);       /* Eq. 30 */
    const float kd = 2.0f * p->gamma_sigma * p->T * kp; /* Eq. 31 */
    *limited = 0;
    if (!(S_d > 0.0f)) {
        delta_d = c->delta_max;
        *limited = 1;
    } else {
        delta_d = c->gap_A * (cbrtf(S0 / S_d) - 1.0f);
        if (delta_d < 0.0f || delta_d > c->delta_max) {
            delta_d = ctl_clamp_float(delta_d, 0.0f, c->delta_max);
            *limited = 1;
        }
    }
    *sigma_d = delta_d * c->r_sigma;                    /* Eq. 28 */
    return kp * (*sigma_d - sigma) - kd * dsigma;
}

void vsamc_eval_quintic(float t, float t0, float T, float q0, float q1, float *q, float *dq,
                        float *ddq)
{
    const float h = q1 - q0;
    float s = (t - t0) / T;
    if (s <= 0.0f) {
        *q = q0; *dq = 0.0f; *ddq = 0.0f;
        return;
    }
    if (s >= 1.0f) {
        *q = q1; *dq = 0.0f; *ddq = 0.0f;
        return;
    }
    /* q = q0 + h (10 s^3 - 15 s^4 + 6 s^5) */
    *q = q0 + h * s * s * s * (10.0f + s * (-15.0f + 6.0f * s));
    *dq = h * s * s * (30.0f + s * (-60.0f + 30.0f * s)) / T;
    *ddq = h * s * (60.0f + s * (-180.0f + 120.0f * s)) / (T * T);
    (void)s;
}
