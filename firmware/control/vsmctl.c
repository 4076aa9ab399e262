/* vsmctl.c - see vsmctl.h (thesis Eqs. 4.15, 3.10, 3.11). */
#include "vsmctl.h"

float vsmctl_compute_deflection(float theta_m, float theta_p, float n_gear)
{
    return theta_m / n_gear - theta_p;
}

float vsmctl_eval_torque(const vsmctl_params *p, float theta_d)
{
    return ((p->c3 * theta_d + p->c2) * theta_d + p->c1) * theta_d + p->c0;
}

float vsmctl_eval_stiffness(const vsmctl_params *p, float theta_d)
{
    return (3.0f * p->c3 * theta_d + 2.0f * p->c2) * theta_d + p->c1;
}
