/* ekf.c - see ekf.h (thesis sections 4.3, 6.4). */
#include "ekf.h"

#include <math.h>

#include "ctl_common.h"

#define IDX(r, c) ((r) * EKF_NX + (c))

void ekf_init(ekf_state *s, const float x0[EKF_NX], const float p0_diag[EKF_NX])
{
    int32_t i;
    for (i = 0; i < EKF_NX * EKF_NX; ++i) {
        s->P[i] = 0.0f;
    }
    for (i = 0; i < EKF_NX; ++i) {
        s->x[i] = x0[i];
        s->P[IDX(i, i)] = p0_diag[i];
    }
}

void ekf_predict(ekf_state *s, const ekf_params *p, float i_motor, float tau_act, float ts)
{
    float F[EKF_NX * EKF_NX];
    float FP[EKF_NX * EKF_NX];
    const float wp = s->x[0], thp = s->x[1], wm = s->x[2], thm = s->x[3];
    const float tpay = s->x[4], k = s->x[5];
    const float sn = sinf(thp), cs = cosf(thp);
    const float thd = thm / p->n_gear - thp;
    const float tv = k * thd;
    const float nb = p->n_gear * p->beta;
    int32_t r, c, j;

    /* state propagation, explicit Euler */
    s->x[0] = wp + ts * (tv + tau_act - p->B_link * wp - tpay * sn) / p->J_p;
    s->x[1] = thp + ts * wp;
    s->x[2] = wm + ts * (p->k_t * i_motor - p->B_motor * wm - nb * tv) / p->J_tot;
    s->x[3] = thm + ts * wm;
    /* x[4], x[5]: random walks */

    /* F = I + Ts df/dx at the prior state */
    for (r = 0; r < EKF_NX * EKF_NX; ++r) {
        F[r] = 0.0f;
    }
    for (r = 0; r < EKF_NX; ++r) {
        F[IDX(r, r)] = 1.0f;
    }
    F[IDX(0, 0)] += ts * (-p->B_link / p->J_p);
    F[IDX(0, 1)] += ts * (-k - tpay * cs) / p->J_p;
    F[IDX(0, 3)] += ts * (k / p->n_gear) / p->J_p;
    F[IDX(0, 4)] += ts * (-sn) / p->J_p;
    F[IDX(0, 5)] += ts * thd / p->J_p;
    F[IDX(1, 0)] += ts;
    F[IDX(2, 1)] += ts * (nb * k) / p->J_tot;
    F[IDX(2, 2)] += ts * (-p->B_motor / p->J_tot);
    F[IDX(2, 3)] += ts * (-nb * k / p->n_gear) / p->J_tot;
    F[IDX(2, 5)] += ts * (-nb * thd) / p->J_tot;
    F[IDX(3, 2)] += ts;

    /* P = F P F^T + Q */
    for (r = 0; r < EKF_NX; ++r) {
        for (c = 0; c < EKF_NX; ++c) {
            float acc = 0.0f;
            for (j = 0; j < EKF_NX; ++j) {
                acc += F[IDX(r, j)] * s->P[IDX(j, c)];
            }
            FP[IDX(r, c)] = acc;
        }
    }
    for (r = 0; r < EKF_NX; ++r) {
        for (c = r; c < EKF_NX; ++c) {
            float acc = 0.0f;
            for (j = 0; j < EKF_NX; ++j) {
                acc += FP[IDX(r, j)] * F[IDX(c, j)];
            }
            if (r == c) {
                acc += p->q[r];
            }
            s->P[IDX(r, c)] = acc;
            s->P[IDX(c, r)] = acc; /* symmetric by construction */
        }
    }
}

int32_t ekf_update(ekf_state *s, const ekf_params *p, float theta_p_meas, float theta_m_meas)
{
    /* H = [e_1; e_3]: PHt = P(:, [1 3]), S = P([1 3],[1 3]) + R (symmetric 2x2) */
    const float s11 = s->P[IDX(1, 1)] + p->r[0];
    const float s12 = s->P[IDX(1, 3)];
    const float s22 = s->P[IDX(3, 3)] + p->r[1];
    const float det = s11 * s22 - s12 * s12;
    const float y1 = theta_p_meas - s->x[1];
    const float y2 = theta_m_meas - s->x[3];
    float Kg[EKF_NX][2];
    float HP[2][EKF_NX];
    float i11, i12, i22;
    int32_t r, c;

    if (!(det > 0.0f) || !ctl_check_finite(det)) {
        return 1;
    }
    i11 = s22 / det;
    i12 = -s12 / det;
    i22 = s11 / det;
    for (r = 0; r < EKF_NX; ++r) {
        const float a = s->P[IDX(r, 1)];
        const float b = s->P[IDX(r, 3)];
        Kg[r][0] = a * i11 + b * i12;
        Kg[r][1] = a * i12 + b * i22;
        HP[0][r] = s->P[IDX(1, r)];
        HP[1][r] = s->P[IDX(3, r)];
    }
    for (r = 0; r < EKF_NX; ++r) {
        s->x[r] += Kg[r][0] * y1 + Kg[r][1] * y2;
    }
    /* P = P - K (H P), then symmetrise */
    for (r = 0; r < EKF_NX; ++r) {
        for (c = 0; c < EKF_NX; ++c) {
            s->P[IDX(r, c)] -= Kg[r][0] * HP[0][c] + Kg[r][1] * HP[1][c];
        }
    }
    for (r = 0; r < EKF_NX; ++r) {
        for (c = r + 1; c < EKF_NX; ++c) {
            const float m = 0.5f * (s->P[IDX(r, c)] + s->P[IDX(c, r)]);
            s->P[IDX(r, c)] = m;
            s->P[IDX(c, r)] = m;
        }
    }
    s->x[4] = ctl_clamp_float(s->x[4], 0.0f, p->tau_pay_max);
    s->x[5] = ctl_clamp_float(s->x[5], p->k_min, p->k_max);
    return 0;
}

int32_t ekf_check_health(const ekf_state *s)
{
    int32_t i;
    if (!ctl_check_all_finite(s->x, EKF_NX) || !ctl_check_all_finite(s->P, EKF_NX * EKF_NX)) {
        return 0;
    }
    for (i = 0; i < EKF_NX; ++i) {
        if (!(s->P[IDX(i, i)] > 0.0f)) {
            return 0;
        }
    }
    return 1;
}
