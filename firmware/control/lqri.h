/* lqri.h - linear state feedback with integral action and feed-forward (thesis section 4.2).
 *
 * State order as Eq. 4.3: x = [omega_p, theta_p, omega_m, theta_m]; e = theta_ref - theta_p.
 * Control law in the sign convention of the closed loop Eq. 4.14 (row 3 has -K_i k_t / J_tot):
 *   u = -(K1 omega_p + K2 theta_p + K3 omega_m + K4 theta_m) - K5 integral(e) + F theta_ref   (Eq. 4.4)
 * u is the motor current [A] (Eq. 4.14 multiplies the gains by k_t).
 * The integral uses the trapezoidal rule of Appendix C: E_k = E_{k-1} + Ts (e_k + e_{k-1}) / 2.
 * Appendix C LQRI gains: K = {0.0046, 0.0988, 0.0002, 0.0085 + 0.02*3, -60.6228/2.5}.
 *
 * Feed-forward (Eqs. 4.5-4.13, steady state with linear stiffness k_L and gravity term G_p):
 *   F = n beta G_p / k_t + K2 + K4 n (G_p / k_L + 1)
 * (the Appendix C expression; the printed Eq. 4.13 writes K4 (G_p/k_L + n), see gainsched.h).
 */
#ifndef LQRI_H
#define LQRI_H

#include <stdint.h>

typedef struct {
    float integral;  /* E = integral of e [rad s] */
    float e_prev;
    int32_t started;
} lqri_state;

void lqri_init(lqri_state *s);
float lqri_compute_feedforward(const float K[5], float G_p, float k_L, float n_gear, float beta,
                               float k_t);
/* One sample: updates the integral with e = theta_ref - x[1] and returns u. */
float lqri_step(lqri_state *s, const float K[5], float F, const float x[4], float theta_ref,
                float ts);

#endif /* LQRI_H */
