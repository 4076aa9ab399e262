/* vsamc.h - controllers of the magnetic variable stiffness joint (VSA-MC paper, "Controller design").
 *
 * Plant (VSA-MC Eq. 12):  M q'' = K(theta - q, sigma) - g(q),   B theta'' + K(theta - q, sigma) = tau_m
 *   q link, theta motor (after the gearbox), deflection phi = theta - q, g(q) = m g l sin(q).
 * Elastic torque (Eqs. 6-11), engaged pole pair 0:
 *   phi_bar = n phi / (2 pi), tau_bar = a phi_bar^3 + b phi_bar^2 + c phi_bar + d,
 *   Delta = clamp(sigma / r_sigma, 0, Delta_max) (Eq. 28), tau_max = tau_max_A (A / (A + Delta))^3 (Eq. 9),
 *   K = tau_max tau_bar, psi = dK/dphi = tau_max (3 a phi_bar^2 + 2 b phi_bar + c) n / (2 pi) (Eq. 11).
 *
 * ESP position control (Eqs. 13-27), tracking form (regulation: q_d constant, dq_d = ddq_d = 0):
 *   qbar = q - q_d, n0 = M ddq_d (Eq. 22)
 *   phi2 = K^-1( K(phi1) - g(q) + D dqbar - n0 )        equivalent deflection eta - qbar (Eq. 14, solved
 *                                                        numerically as the paper says); phi1 = theta - q
 *   dphi2 = ( psi1 dphi1 + (dK/dsigma(phi1) - dK/dsigma(phi2)) dsigma - g'(q) dq + D ddqbar ) / psi2
 *   ddqbar = (K(phi1) - g(q)) / M - ddq_d   link acceleration error from the model (Eq. 12)
 *   eta = qbar + phi2,  deta = dqbar + dphi2
 *   ubar  = -K_p eta - K_D deta                                                   (Eq. 20, eta_d = 0)
 *   utilde = (1 - psi2/psi1) K(phi2) + (psi2/psi1) ubar                           (Eq. 19)
 *   uhat   = g(q) - D dqbar + n0 + B ddq_d                                        (Eqs. 18/25)
 *   tau_m  = uhat + utilde                                                        (Eq. 17)
 * The terms with third or higher derivatives of the link position (q''', the d^2(D q)/dt^2, g'' and
 * n1, n2 terms of Eqs. 15-25) are dropped, as the paper does in its simulations; q'' is not measured
 * but taken from the model (first row of Eq. 12), because dropping it too made the loop unstable
 * with the assumed joint inertias (tests/test_control_vsamc.py).  The sign of
 * n0 follows from the target dynamics (21): perfect tracking needs K(phi1) = g + M ddq_d.
 * Gains (Eqs. 26, 27): K_D = 2 gamma_motor sqrt(B (K_p + S)), D = 2 gamma_link sqrt(M S), with S the
 * joint stiffness at zero deflection for the current gap.
 *
 * ES-pi impedance control (Eqs. 32-38) with K = K_e (eta - q) (Eq. 34), K_e = S:
 *   eta   = theta - q_d + (K_D dqbar + K_P qbar - M ddq_d - g(q)) / K_e                (Eq. 38)
 *   deta  = dtheta - dq_d + (K_D ddqbar + K_P dqbar - g'(q) dq) / K_e
 *   tau_m = -D_eta deta + (B + M) ddq_d - K_D dqbar - K_P qbar + g(q) - B K_P ddqbar / K_e  (Eqs. 35, 37)
 *   ddqbar = (K(phi1) - g(q)) / M - ddq_d from the model (Eq. 12)
 * K_P, K_D are the virtual link stiffness and damping (K_q, D_q of Eq. 32), D_eta the motor damping;
 * the q''' terms (B K_e^-1 K_D q''', B K_e^-1 n'') dropped as above; without the model q'' terms the
 * linearised loop is unstable for the default gains.  The paper's plant has g(q) but Eqs. 35/37 do not
 * compensate it; the g(q) terms here make q_d the equilibrium (set m g l = 0 for the printed law).
 *
 * Stiffness adjustment (Eqs. 28-31): Delta_d from S_d = S0 (A / (A + Delta_d))^3 (Eqs. 9, 11 at zero
 * deflection), sigma_d = Delta_d r_sigma (Eq. 28), tau_sigma = K_Psigma (sigma_d - sigma) - K_Dsigma dsigma,
 * K_Psigma = B_sigma / T^2 (Eq. 30), K_Dsigma = 2 gamma_sigma T K_Psigma (Eq. 31).
 */
#ifndef VSAMC_H
#define VSAMC_H

#include <stdint.h>

typedef struct {
    float n_poles;     /* n (Eq. 8) */
    float tau_max_A;   /* K / A^3 [N m] (Eq. 9) */
    float gap_A;       /* A [m] */
    float delta_max;   /* largest additional gap [m] */
    float r_sigma;     /* sigma = Delta r_sigma [rad/m] (Eq. 28) */
    float a, b, c, d;  /* normalised cubic (Eq. 7) */
} vsamc_coupler;

typedef struct {
    float K;       /* elastic torque [N m] */
    float psi;     /* dK/dphi [N m/rad] */
    float dK_dsigma; /* [N m/rad of sigma] */
    float phi_bar; /* equivalent deflection */
} vsamc_elastic;

float vsamc_compute_gap(const vsamc_coupler *c, float sigma);
float vsamc_compute_tau_max(const vsamc_coupler *c, float sigma);
void vsamc_eval_elastic(const vsamc_coupler *c, float phi, float sigma, vsamc_elastic *out);
/* Stiffness at zero deflection S0(sigma) = tau_max c n / (2 pi). */
float vsamc_eval_stiffness0(const vsamc_coupler *c, float sigma);
/* Largest |phi_bar| the inversion returns: a torque beyond K(+-0.95) saturates there, where
 * psi > 0 still (psi = 0 at +-100 %, the coupler's torque maximum). */
#define VSAMC_PHI_BAR_SAT 0.95f

/* Solves K(phi, sigma) = tau for phi with |phi_bar| <= VSAMC_PHI_BAR_SAT; returns 1 if tau was
 * outside that range (phi saturated at +-VSAMC_PHI_BAR_SAT), else 0. */
int32_t vsamc_invert_elastic(const vsamc_coupler *c, float tau, float sigma, float *phi);

typedef struct {
    float M, B, mgl;          /* link inertia, motor inertia, gravity torque amplitude */
    float K_p, gamma_link, gamma_motor; /* ESP (Eqs. 20, 26, 27) */
} vsamc_esp_params;

typedef struct {
    float tau_m, eta, deta, phi2, psi1, psi2, K_D, D;
    int32_t saturated; /* 1 if phi2 hit +-100 % */
} vsamc_esp_result;

typedef struct {
    float q, dq, theta, dtheta, sigma, dsigma; /* measured */
    float q_d, dq_d, ddq_d;                    /* desired trajectory */
} vsamc_signals;

void vsamc_compute_esp(const vsamc_coupler *c, const vsamc_esp_params *p, const vsamc_signals *s,
                       vsamc_esp_result *out);

typedef struct {
    float M, B, mgl;
    float K_P, K_D, D_eta; /* virtual stiffness, virtual damping, motor damping */
} vsamc_espi_params;

typedef struct {
    float tau_m, eta, deta, K_e;
} vsamc_espi_result;

void vsamc_compute_espi(const vsamc_coupler *c, const vsamc_espi_params *p, const vsamc_signals *s,
                        vsamc_espi_result *out);

typedef struct {
    float B_sigma, T, gamma_sigma;
} vsamc_stiffness_params;

/* Returns tau_sigma; *sigma_d gets the set point; *limited = 1 if S_d was outside [S(delta_max), S(0)]. */
float vsamc_compute_stiffness_pd(const vsamc_coupler *c, const vsamc_stiffness_params *p, float S_d,
                                 float sigma, float dsigma, float *sigma_d, int32_t *limited);

/* Quintic rest-to-rest trajectory q0 -> q1 over [t0, t0 + T] (VSA-MC simulation tests). */
void vsamc_eval_quintic(float t, float t0, float T, float q0, float q1, float *q, float *dq,
                        float *ddq);

#endif /* VSAMC_H */
