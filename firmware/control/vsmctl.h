/* vsmctl.h - VSM model used by the controller (thesis Eqs. 4.15, 3.10, 3.11).
 *
 * Deflection  theta_d = theta_m / n - theta_p                         (Eq. 4.15)
 * Torque      tau_vsm = c3 theta_d^3 + c2 theta_d^2 + c1 theta_d + c0 (Eq. 3.10, N m)
 * Stiffness   K_vsm   = 3 c3 theta_d^2 + 2 c2 theta_d + c1            (Eq. 3.11 = d tau_vsm/d theta_d)
 * Positive tau_vsm drives the link towards positive theta_p (docs/architecture.md, conventions).
 */
#ifndef VSMCTL_H
#define VSMCTL_H

typedef struct {
    float c3; /* 15.13 N m/rad^3 (Eq. 3.10) */
    float c2; /* 2.319e-16 */
    float c1; /* 1.596 N m/rad */
    float c0; /* -5.151e-17 N m */
} vsmctl_params;

float vsmctl_compute_deflection(float theta_m, float theta_p, float n_gear);
float vsmctl_eval_torque(const vsmctl_params *p, float theta_d);
float vsmctl_eval_stiffness(const vsmctl_params *p, float theta_d);

#endif /* VSMCTL_H */
