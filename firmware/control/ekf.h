/* ekf.h - extended Kalman filter for the exoskeleton (thesis sections 4.3, 6.4).
 *
 * State (6):  x = [omega_p, theta_p, omega_m, theta_m, tau_pay, k_vsm]
 *   the four mechanical states in the order of Eq. 4.3, the payload torque amplitude tau_pay [N m]
 *   (gravity torque tau_pay sin theta_p) and the VSM stiffness k_vsm [N m/rad], both random walks.
 * Process model (Eqs. 3.12/3.14 without Coulomb friction and self-locking; VSM linear in the
 * deflection with the estimated stiffness, tau_vsm = k_vsm theta_d, theta_d = theta_m/n - theta_p,
 * i.e. the k_L of Eq. 4.2 tracked on-line):
 *   J_p omega_p'   = tau_vsm + tau_act - B_link omega_p - tau_pay sin(theta_p)   B_link = B_vsm + B_p
 *   J_tot omega_m' = k_t i - B_motor omega_m - n beta tau_vsm                    B_motor = B_m + beta B_vsm
 * discretised with explicit Euler, x_k = x_{k-1} + Ts f(x_{k-1}, i, tau_act), F = I + Ts df/dx.
 * Measurements: z = [theta_p, theta_m] (the two encoders), H selects states 1 and 3; R is
 * diagonal, so the joint update with the 2x2 innovation covariance equals two scalar updates in
 * sequence (theta_p, then theta_m; no matrix inverse, section 6.4), P = (I - K H) P each.  After
 * the update tau_pay and k_vsm are clamped to [0, tau_pay_max] and [k_min, k_max].  Q and R are
 * per-sample variances.
 * Cost (soft float, ekf.c): P is stored full and symmetric but only its upper triangle is
 * computed, and the zeros and ones of F = I + Ts df/dx are skipped; sin/cos from fastmath.h.
 */
#ifndef EKF_H
#define EKF_H

#include <stdint.h>

#define EKF_NX 6

typedef struct {
    float J_p, B_link, J_tot, B_motor, n_gear, beta, k_t;
    float q[EKF_NX];  /* process noise variances per sample */
    float r[2];       /* measurement noise variances: theta_p, theta_m */
    float tau_pay_max, k_min, k_max;
} ekf_params;

typedef struct {
    float x[EKF_NX];
    float P[EKF_NX * EKF_NX]; /* row-major */
} ekf_state;

void ekf_init(ekf_state *s, const float x0[EKF_NX], const float p0_diag[EKF_NX]);
void ekf_predict(ekf_state *s, const ekf_params *p, float i_motor, float tau_act, float ts);
/* Returns 1 if an innovation variance was not positive and finite: that scalar update and the
 * ones after it are skipped (for the first measurement: the whole update), else 0. */
int32_t ekf_update(ekf_state *s, const ekf_params *p, float theta_p_meas, float theta_m_meas);
/* 1 if x and P are finite and the diagonal of P positive. */
int32_t ekf_check_health(const ekf_state *s);

#endif /* EKF_H */
