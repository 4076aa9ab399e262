/* ekf.c - see ekf.h (thesis sections 4.3, 6.4). */
#include "ekf.h"

#include <math.h>

#include "ctl_common.h"
#include "fastmath.h"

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

/* Mirrors the upper triangle of P into the lower one (copies, no arithmetic). */
static void ekf_mirror_upper(float *P)
{
    int32_t r, c;
    for (r = 1; r < EKF_NX; ++r) {
        for (c = 0; c < r; ++c) {
            P[IDX(r, c)] = P[IDX(c, r)];
        }
    }
}

/* F = I + Ts df/dx has this pattern (x = [omega_p, theta_p, omega_m, theta_m, tau_pay, k]):
 *   row 0: f00 f01  .  f03 f04 f05      f00 = 1 - Ts B_link/J_p, f01 = -Ts (k + tau_pay cos)/J_p,
 *   row 1: Ts   1   .   .   .   .       f03 = Ts k/(n J_p), f04 = -Ts sin/J_p, f05 = Ts thd/J_p
 *   row 2:  .  f21 f22 f23  .  f25      f21 = Ts n beta k/J_tot, f22 = 1 - Ts B_motor/J_tot,
 *   row 3:  .   .  Ts   1   .   .       f23 = -f21/n, f25 = -Ts n beta thd/J_tot
 *   rows 4, 5: identity (random walks).
 * P' = F P F^T + Q is symmetric: only its upper triangle is computed, from G = F P, whose rows
 * 4 and 5 are rows of P and of whose rows 2 and 3 only the columns 1..5 and 2..5 are needed.
 * Ones and zeros of F cost nothing: 83 multiplies and 80 adds instead of 432 + 432 (general
 * 6x6 products; of those, the lower triangle was computed and thrown away). */
void ekf_predict(ekf_state *s, const ekf_params *p, float i_motor, float tau_act, float ts)
{
    float G[4][EKF_NX];
    float *P = s->P;
    const float wp = s->x[0], thp = s->x[1], wm = s->x[2], thm = s->x[3];
    const float tpay = s->x[4], k = s->x[5];
    const float inv_n = 1.0f / p->n_gear;
    const float hp = ts / p->J_p;   /* Ts / J_p */
    const float hm = ts / p->J_tot; /* Ts / J_tot */
    const float thd = thm * inv_n - thp;
    const float tv = k * thd;
    const float nb = p->n_gear * p->beta;
    float sn, cs;
    float f00, f01, f03, f04, f05, f21, f22, f23, f25;
    int32_t c;

    ctl_sincosf(thp, &sn, &cs);

    /* state propagation, explicit Euler */
    s->x[0] = wp + hp * (tv + tau_act - p->B_link * wp - tpay * sn);
    s->x[1] = thp + ts * wp;
    s->x[2] = wm + hm * (p->k_t * i_motor - p->B_motor * wm - nb * tv);
    s->x[3] = thm + ts * wm;
    /* x[4], x[5]: random walks */

    /* the non-trivial entries of F at the prior state */
    f00 = 1.0f - hp * p->B_link;
    f01 = -hp * (k + tpay * cs);
    f03 = hp * k * inv_n;
    f04 = -hp * sn;
    f05 = hp * thd;
    f21 = hm * nb * k;
    f22 = 1.0f - hm * p->B_motor;
    f23 = -f21 * inv_n;
    f25 = -hm * nb * thd;

    /* G = F P, rows 0..3 (rows 4, 5 of G are rows 4, 5 of P) */
    for (c = 0; c < EKF_NX; ++c) {
        G[0][c] = f00 * P[IDX(0, c)] + f01 * P[IDX(1, c)] + f03 * P[IDX(3, c)]
                  + f04 * P[IDX(4, c)] + f05 * P[IDX(5, c)];
        G[1][c] = ts * P[IDX(0, c)] + P[IDX(1, c)];
    }
    for (c = 1; c < EKF_NX; ++c) {
        G[2][c] = f21 * P[IDX(1, c)] + f22 * P[IDX(2, c)] + f23 * P[IDX(3, c)] + f25 * P[IDX(5, c)];
    }
    for (c = 2; c < EKF_NX; ++c) {
        G[3][c] = ts * P[IDX(2, c)] + P[IDX(3, c)];
    }

    /* upper triangle of P' = G F^T + Q; column c of F^T is row c of F.  Columns 4 and 5 first:
     * P'(r, 4) = G(r, 4), P'(r, 5) = G(r, 5), so P(4..5, 4..5) keep their values. */
    for (c = 0; c < 4; ++c) {
        P[IDX(c, 4)] = G[c][4];
        P[IDX(c, 5)] = G[c][5];
    }
    P[IDX(4, 4)] += p->q[4];
    P[IDX(5, 5)] += p->q[5];
    /* column 3 (row 3 of F: Ts e_2 + e_3) */
    for (c = 0; c < 4; ++c) {
        P[IDX(c, 3)] = ts * G[c][2] + G[c][3];
    }
    P[IDX(3, 3)] += p->q[3];
    /* column 2 (row 2 of F) */
    for (c = 0; c < 3; ++c) {
        P[IDX(c, 2)] = f21 * G[c][1] + f22 * G[c][2] + f23 * G[c][3] + f25 * G[c][5];
    }
    P[IDX(2, 2)] += p->q[2];
    /* column 1 (row 1 of F: Ts e_0 + e_1) */
    P[IDX(0, 1)] = ts * G[0][0] + G[0][1];
    P[IDX(1, 1)] = ts * G[1][0] + G[1][1] + p->q[1];
    /* column 0 (row 0 of F) */
    P[IDX(0, 0)] = f00 * G[0][0] + f01 * G[0][1] + f03 * G[0][3] + f04 * G[0][4] + f05 * G[0][5]
                   + p->q[0];
    ekf_mirror_upper(P);
}

/* One scalar measurement z of state j with variance r: s = P_jj + r, K = P(:, j) / s,
 * x += K (z - x_j), P -= K P(j, :).  Reads and writes the upper triangle of P only.  Returns 0,
 * or 1 when s is not positive and finite (nothing changed). */
static int32_t ekf_update_scalar(ekf_state *s, int32_t j, float z, float r)
{
    float *P = s->P;
    const float sj = P[IDX(j, j)] + r;
    float pj[EKF_NX], kg[EKF_NX];
    float inv, y;
    int32_t a, b;

    if (!(sj > 0.0f) || !ctl_check_finite(sj)) {
        return 1;
    }
    inv = 1.0f / sj;
    y = z - s->x[j];
    for (a = 0; a < EKF_NX; ++a) {
        pj[a] = (a <= j) ? P[IDX(a, j)] : P[IDX(j, a)];
        kg[a] = pj[a] * inv;
        s->x[a] += kg[a] * y;
    }
    for (a = 0; a < EKF_NX; ++a) {
        for (b = a; b < EKF_NX; ++b) {
            P[IDX(a, b)] -= kg[a] * pj[b];
        }
    }
    return 0;
}

int32_t ekf_update(ekf_state *s, const ekf_params *p, float theta_p_meas, float theta_m_meas)
{
    /* H = [e_1; e_3] with R = diag(r0, r1): the joint update with the 2x2 innovation covariance
     * equals two scalar updates in sequence (theta_p, then theta_m), one division each. */
    int32_t bad = ekf_update_scalar(s, 1, theta_p_meas, p->r[0]);
    if (!bad) {
        bad = ekf_update_scalar(s, 3, theta_m_meas, p->r[1]);
    }
    ekf_mirror_upper(s->P);
    if (bad) {
        return 1;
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
