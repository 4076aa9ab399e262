/*
 * VSM - the variable stiffness mechanism as an algebraic FMU (no continuous states).
 *
 * theta_d = theta_in - theta_out (thesis Eq. 4.15 with theta_in = theta_m/n),
 * tau_vsm = tau(theta_d) + d_vsm (omega_in - omega_out), k_vsm = d tau / d theta_d,
 * with tau(theta_d) from fmus/physics/vsm.c:
 *   vsm_type 1: polynomial fit, thesis Eqs. 3.10/3.11;
 *   vsm_type 2: rubber-band geometry, thesis Eqs. 3.1-3.9, Appendix A, Table 3.1;
 *   vsm_type 3: magnetic coupler, VSA-MC Eqs. 6-11.  The engaged pole pair (pole_index)
 *               is a discrete variable: between events the torque is the smooth cubic
 *               around that pole pair; the event indicator z_slip = (1 + h)^2 - x^2 crosses zero
 *               at 100 % equivalent deflection (x = +-1), and model_event_update moves
 *               to the pole pair the deflection now belongs to (slip, torque jumps from
 *               +-tau_max to -+tau_max) and counts the slipped pole pairs.
 */
#include "model_vars.h"
#include "vsm.h"
#include "vsm_model_params.h"

#include <stdlib.h>

static double deflection(const ModelData *m)
{
    return m->r[R_theta_in] - m->r[R_theta_out];   /* Eq. 4.15 */
}

void model_initialize(ModelData *m)
{
    const VsmParams p = vsm_params_from_model(m);
    m->i[I_slip_count] = 0;
    m->i[I_pole_index] = (p.type == VSM_TYPE_MAGNETIC)
                             ? (int32_t)vsm_mag_pole_index(&p.mag, deflection(m))
                             : 0;
}

int model_validate(const ModelData *m, char *msg, size_t len)
{
    const VsmParams p = vsm_params_from_model(m);
    return vsm_validate(&p, msg, len);
}

void model_evaluate(ModelData *m)
{
    const VsmParams p = vsm_params_from_model(m);
    const double theta_d = deflection(m);
    const int k = (int)m->i[I_pole_index];
    const VsmOut o = vsm_eval(&p, theta_d, k);

    m->r[R_theta_d] = theta_d;
    m->r[R_tau_vsm] = o.tau + m->r[R_d_vsm] * (m->r[R_omega_in] - m->r[R_omega_out]);
    m->r[R_k_vsm] = o.k;
    if (p.type == VSM_TYPE_MAGNETIC) {
        m->r[R_phi_equiv] = vsm_mag_local_deflection(&p.mag, theta_d, k);
        m->r[R_z_slip] = vsm_mag_slip_indicator(&p.mag, theta_d, k);
    } else {
        m->r[R_phi_equiv] = 0.0;
        m->r[R_z_slip] = 1.0;
    }
}

bool model_event_update(ModelData *m)
{
    const VsmParams p = vsm_params_from_model(m);
    if (p.type == VSM_TYPE_MAGNETIC) {
        const int k_old = (int)m->i[I_pole_index];
        const int k_new = vsm_mag_slip_update(&p.mag, deflection(m), k_old);
        if (k_new != k_old) {
            m->i[I_slip_count] += (int32_t)abs(k_new - k_old);
            m->i[I_pole_index] = (int32_t)k_new;
        }
    }
    model_evaluate(m);
    return false;   /* no continuous states */
}
