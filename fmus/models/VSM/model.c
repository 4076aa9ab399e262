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

#include <stdlib.h>

static VsmParams vsm_params(const ModelData *m)
{
    VsmParams p;
    p.type = (int)m->i[I_vsm_type];
    p.poly.c3 = m->r[R_poly_c3];
    p.poly.c2 = m->r[R_poly_c2];
    p.poly.c1 = m->r[R_poly_c1];
    p.poly.c0 = m->r[R_poly_c0];
    p.geom.n_sections = (int)m->i[I_N_sections];
    p.geom.k_s = m->r[R_k_s];
    p.geom.f0 = m->r[R_F0];
    p.geom.l13 = m->r[R_L13];
    p.geom.l1 = m->r[R_l1];
    p.geom.l3 = m->r[R_l3];
    p.geom.r_pulley = m->r[R_R_pulley];
    p.mag.n_poles = (int)m->i[I_mag_n_poles];
    p.mag.tau_max_a = m->r[R_mag_tau_max_a];
    p.mag.gap_a = m->r[R_mag_gap_A];
    p.mag.a = m->r[R_mag_a];
    p.mag.b = m->r[R_mag_b];
    p.mag.c = m->r[R_mag_c];
    p.mag.d = m->r[R_mag_d];
    p.gap_delta = m->r[R_mag_gap_delta];
    return p;
}

static double deflection(const ModelData *m)
{
    return m->r[R_theta_in] - m->r[R_theta_out];   /* Eq. 4.15 */
}

void model_initialize(ModelData *m)
{
    const VsmParams p = vsm_params(m);
    m->i[I_slip_count] = 0;
    m->i[I_pole_index] = (p.type == VSM_TYPE_MAGNETIC)
                             ? (int32_t)vsm_mag_pole_index(&p.mag, deflection(m))
                             : 0;
}

int model_validate(const ModelData *m, char *msg, size_t len)
{
    const VsmParams p = vsm_params(m);
    return vsm_validate(&p, msg, len);
}

void model_evaluate(ModelData *m)
{
    const VsmParams p = vsm_params(m);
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
    const VsmParams p = vsm_params(m);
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
