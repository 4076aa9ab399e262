/* admittance.h - high-level control: admittance filters (thesis chapter 5).
 *
 * Constant admittance (Eq. 5.1):  Y_v(s) = theta_ref / tau = 1 / (M_a s^2 + B_a s + G_a)
 * as the state model  M_a theta_ref'' + B_a theta_ref' + G_a theta_ref = tau.
 * Discretisations (sample period Ts):
 *   ADMITTANCE_TUSTIN (default): trapezoidal rule on the state model, which for constant
 *     parameters is exactly the bilinear transform s = (2/Ts)(z-1)/(z+1) of Eq. 5.1.  A-stable, so
 *     any M_a >= 0, B_a, G_a >= 0 with M_a + B_a Ts/2 + G_a Ts^2/4 > 0 is stable; tau enters with
 *     direct feed-through (tau_k and tau_{k-1}).
 *   ADMITTANCE_EULER: the semi-implicit Euler of Appendix C (what ran):
 *     omega_k = omega_{k-1} + Ts (tau_k - B_a omega_{k-1} - G_a theta_{k-1}) / M_a,
 *     theta_k = theta_{k-1} + Ts omega_k.  Needs M_a > 0; unstable when B_a Ts / M_a is large.
 *
 * Adaptive admittance (Eqs. 5.7-5.9):  M_a = f J_hat,  G_a = f tau_pay_hat, B_a constant, where
 *   f = tau_act / tau_pay is the fraction of the payload the user should feel (Eq. 5.9) and the
 *   controller parameter advantage = 1 - f is the assisted fraction (sections 5.2, 7.3: advantage 0 =
 *   low impedance, the user feels the whole payload).  Eqs. 5.7/5.8 as printed divide by k_0; that
 *   contradicts Eq. 5.9 and the worked example Eq. 5.10 (M_a = J_p/2, G_a = tau_pay/2 to feel half),
 *   which this form reproduces (f = 0.5).  M_a and G_a are clamped to configured ranges
 *   (Table 5.1: 0.001 < M_a < 0.1).
 *
 * Modified interaction torque for a payload in the hand (Eqs. 5.11-5.12):
 *   tau_b = tau_act + k tau_pay sin(theta_p),  k = k_0 + G_a / tau_pay
 *   computed as tau_act + (k_0 tau_pay + G_a) sin(theta_p) (identical, no division by tau_pay).
 *
 * Sensorless interaction torque (sections 5.2, 7.4): from the link statics of Eq. 3.14,
 *   tau_act_hat = tau_arm sin(theta_p) - tau_vsm, tau_arm = own-arm gravity torque amplitude
 *   (0 gives the thesis' lightweight-arm approximation tau_act = -tau_vsm).
 */
#ifndef ADMITTANCE_H
#define ADMITTANCE_H

#include <stdint.h>

enum {
    ADMITTANCE_TUSTIN = 0,
    ADMITTANCE_EULER = 1
};

typedef struct {
    float theta;     /* theta_ref [rad] */
    float omega;     /* d theta_ref / dt [rad/s] */
    float tau_prev;  /* previous input (Tustin) */
    int32_t method;  /* ADMITTANCE_* */
} admittance_state;

void admittance_init(admittance_state *s, int32_t method, float theta0, float tau0);
/* One sample with input tau; returns theta_ref. */
float admittance_step(admittance_state *s, float M_a, float B_a, float G_a, float tau, float ts);

/* Eqs. 5.7/5.8 (see above); felt = f. Results clamped into [M_min, M_max], [G_min, G_max]. */
void admittance_adapt_params(float felt, float J_hat, float tau_pay_hat, float M_min, float M_max,
                             float G_min, float G_max, float *M_a, float *G_a);

/* Eqs. 5.11/5.12 */
float admittance_modify_interaction(float tau_act, float tau_pay_hand, float k_0, float G_a,
                                    float theta_p);

/* Sensorless tau_act estimate (sections 5.2, 7.4) */
float admittance_estimate_interaction(float tau_vsm, float theta_p, float tau_arm);

#endif /* ADMITTANCE_H */
