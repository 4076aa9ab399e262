/* vsamc_controller.h - top-level controller of the VSA-MC magnetic joint (VSA-MC "Controller design"):
 * ESP position control (Eqs. 13-27) or ES-pi impedance control (Eqs. 32-38) for the main motor and
 * the stiffness-adjustment PD (Eqs. 28-31), once per sample:
 *
 *   vsamc_params p; vsamc_ctl_state s; vsamc_inputs in; vsamc_outputs out;
 *   vsamc_params_set_defaults(&p); vsamc_params_validate(&p) == VSAMC_PARAM_OK;
 *   vsamc_controller_init(&s, &p); every p.ts: vsamc_controller_step(&s, &p, &in, &out);
 *
 * Inputs are the joint's measured positions and speeds (q, dq, theta, dtheta, sigma, dsigma) in
 * engineering units, the desired link trajectory (external, or the quintic of the paper's tests
 * generated inside) and the desired stiffness S_d.  Signs: phi = theta - q, positive elastic torque
 * drives q positive (VSA-MC Eq. 12).  Faults (safety.h) force tau_m = tau_sigma = 0, enable = 0.
 * Defaults are those of fmus/models/MagneticVSAJoint (assumptions there) and the paper's gains
 * gamma_1 = gamma_2 = 1, gamma_sigma = 1 (K_p = 1000 instead of the paper's 10000, see README).
 */
#ifndef VSAMC_CONTROLLER_H
#define VSAMC_CONTROLLER_H

#include <stdint.h>

enum { VSAMC_MODE_ESP = 1, VSAMC_MODE_ESPI = 2 };
enum { VSAMC_TRAJ_EXTERNAL = 0, VSAMC_TRAJ_QUINTIC = 1 };

typedef struct {
    float ts;
    int32_t mode;        /* VSAMC_MODE_* */
    int32_t traj_mode;   /* VSAMC_TRAJ_* */
    int32_t stiffness_control; /* 1: run the PD of Eqs. 28-31 on S_d; 0: tau_sigma = 0 */
    /* coupler (Eqs. 6-11, 28) */
    float n_poles, tau_max_A, gap_A, delta_max, r_sigma, mag_a, mag_b, mag_c, mag_d;
    /* joint (Eq. 12) */
    float M, B, mgl;
    /* ESP (Eqs. 20, 26, 27) */
    float K_p, gamma_link, gamma_motor;
    /* ES-pi (Eqs. 32-38) */
    float K_P_imp, K_D_imp, D_eta;
    /* stiffness PD (Eqs. 29-31) */
    float B_sigma, T_sigma, gamma_sigma;
    /* internal quintic trajectory */
    float traj_t0, traj_T, traj_q0, traj_q1;
    /* limits */
    float tau_m_max, tau_sigma_max;
} vsamc_params;

typedef struct {
    float q, dq, theta, dtheta, sigma, dsigma;
    float q_d, dq_d, ddq_d;   /* VSAMC_TRAJ_EXTERNAL */
    float S_d;                /* desired stiffness [N m/rad] */
} vsamc_inputs;

typedef struct {
    float tau_m, tau_sigma;
    int32_t enable;
    float q_d, dq_d, ddq_d;
    float eta, deta, phi, phi2, stiffness, K_D, D, sigma_d;
    uint32_t faults, status;
} vsamc_outputs;

typedef struct {
    int32_t initialised;
    uint32_t faults;
    uint32_t step_count;
} vsamc_ctl_state;

enum {
    VSAMC_PARAM_OK = 0, VSAMC_PARAM_TS, VSAMC_PARAM_MODE, VSAMC_PARAM_COUPLER, VSAMC_PARAM_JOINT,
    VSAMC_PARAM_GAINS, VSAMC_PARAM_STIFFNESS, VSAMC_PARAM_TRAJ, VSAMC_PARAM_LIMITS, VSAMC_PARAM_NONFINITE
};

void vsamc_params_set_defaults(vsamc_params *p);
int32_t vsamc_params_validate(const vsamc_params *p);
const char *vsamc_params_describe(int32_t code);
void vsamc_controller_init(vsamc_ctl_state *s, const vsamc_params *p);
void vsamc_controller_step(vsamc_ctl_state *s, const vsamc_params *p, const vsamc_inputs *in,
                           vsamc_outputs *out);

#endif /* VSAMC_CONTROLLER_H */
