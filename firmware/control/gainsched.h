/* gainsched.h - gain-scheduled LQR (thesis section 4.3, Appendix B, Appendix C).
 *
 * State vector (thesis Eq. 4.3 order): x = [omega_p, theta_p, omega_m, theta_m]
 *   omega_p, theta_p  link speed [rad/s] and angle [rad] (0 = hanging down)
 *   omega_m, theta_m  motor speed and angle [rad/s, rad], theta_m / n = link-frame angle
 * Control law (Appendix C):  u = -(K1 omega_p + K2 theta_p + K3 omega_m + K4 theta_m) + F theta_ref
 * Each gain K_i is a 2-D polynomial in x = tau_pay_hat [N m] and y = K_vsm_hat [N m/rad]:
 *   K_i = sum_j c_j x^px_j y^py_j  (monomials listed explicitly, Appendix B order, see gainsets/).
 * A gain set is DATA: codegen/gains.py turns firmware/control/gainsets/<name>.toml into the
 * const struct of build/gen/control/gainset_<name>.h, each gain already laid out for Horner's
 * scheme (gainsched_poly), so evaluating it needs no sorting or bookkeeping at run time.
 *
 * Feed-forward (Appendix C code; the steady-state derivation of Eqs. 4.5-4.13):
 *   F = K2 + K4 n (tau_pay/K_vsm + 1) + n beta tau_pay / k_out
 * with k_out = k_t when u is a current [A] and 1 when u is a motor torque [N m].  The printed
 * Eq. 4.13 reads K4 (G_p/k_L + n); the steady state theta_m = n (G_p/k_L + 1) theta_p gives
 * K4 n (G_p/k_L + 1), which is what the code computes and what is implemented here.
 */
#ifndef GAINSCHED_H
#define GAINSCHED_H

#include <stdint.h>

#define GAINSCHED_MAX_POWER 8 /* powers 0..7 of x and of y */
#define GAINSCHED_N_GAINS 4

enum {
    GAINSCHED_OUTPUT_CURRENT = 0,      /* u in A (thesis set: Appendix C I = u) */
    GAINSCHED_OUTPUT_MOTOR_TORQUE = 1  /* u in N m at the motor, current = u / k_t */
};

enum {
    GAINSCHED_FF_NONE = 0,        /* F = 0 */
    GAINSCHED_FF_APPENDIX_C = 1   /* F as above */
};

/* One gain in the Horner layout of gainsched_eval_poly, written by codegen/gains.py from the
 * monomial list of the gain-set file:  K = sum_i x^i q_i(y),  q_i(y) = sum_j c[i][j] y^j. */
typedef struct {
    int8_t top_x;                       /* highest power of x present; -1: K = 0 */
    int8_t top_y[GAINSCHED_MAX_POWER];  /* per power i of x: highest power of y, -1: none */
    float c[GAINSCHED_MAX_POWER][GAINSCHED_MAX_POWER]; /* c[i][j] of x^i y^j, 0 when absent */
} gainsched_poly;

typedef struct {
    int32_t id;                 /* selects the set at initialisation (parameter gainset_id) */
    const char *name;
    int32_t output_kind;        /* GAINSCHED_OUTPUT_* */
    int32_t feedforward;        /* GAINSCHED_FF_* */
    float x_min, x_max;         /* scheduling domain of tau_pay_hat [N m] (inputs are clamped) */
    float y_min, y_max;         /* scheduling domain of K_vsm_hat [N m/rad] */
    gainsched_poly gain[GAINSCHED_N_GAINS]; /* K1..K4 in the state order above */
} gainsched_set;

float gainsched_eval_poly(const gainsched_poly *p, float x, float y);

/* Evaluates K1..K4 at (x, y) clamped into the set's domain; returns 1 if clamping was needed. */
int32_t gainsched_eval_gains(const gainsched_set *set, float x, float y, float K[GAINSCHED_N_GAINS]);

/* F = K2 + K4 n (tau_pay / k_vsm + 1) + n beta tau_pay / k_out (see above). */
float gainsched_compute_feedforward(const float K[GAINSCHED_N_GAINS], float tau_pay, float k_vsm,
                                    float n_gear, float beta, float k_out);

/* u = -K . x + F theta_ref, x in the state order above. */
float gainsched_compute_control(const float K[GAINSCHED_N_GAINS], const float x[4], float F,
                                float theta_ref);

#endif /* GAINSCHED_H */
