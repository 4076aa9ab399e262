/*
 * MagneticVSAJoint - the VSA-MC joint of seed 001 (Shardyko et al.), Eq. 12 with the
 * magnetic coupler of Eqs. 6-11 (fmus/physics/vsm.c) and the adjustment drive of Eq. 29.
 *
 *   M ddq        = K(theta - q, sigma) - g(q) + tau_ext - D_link dq           (Eq. 12)
 *   B ddtheta    = tau_m - K(theta - q, sigma) - D_motor dtheta              (Eq. 12)
 *   B_sigma ddsigma = tau_sigma                                              (Eq. 29)
 *   Delta = sigma / r_sigma (Eq. 28), clamped to the screw travel [0, delta_max];
 *   K = tau_bar(x) tau_max(Delta), x = n phi/(2 pi f) - 2k (Eqs. 6-9, f = mag_full_pitch, 1 as
 *   printed), k = engaged pole pair.
 * The screw is non-backdrivable (paper, controller section), so the magnetic axial force
 * does not appear in Eq. 29.  Slip (push-through at 100 % equivalent deflection) is a state
 * event: z_slip = (1 + h)^2 - x^2 crosses zero, model_event_update moves k to the pole pair the
 * deflection now belongs to and counts the slip; the states are continuous, the elastic
 * torque jumps from +-tau_max to -+tau_max.
 */
#include "model_vars.h"
#include "vsm.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

static VsmMagParams mag_params(const ModelData *m)
{
    VsmMagParams p;
    p.n_poles = (int)m->i[I_mag_n_poles];
    p.full_pitch = m->r[R_mag_full_pitch];
    p.tau_max_a = m->r[R_mag_tau_max_a];
    p.gap_a = m->r[R_mag_gap_A];
    p.a = m->r[R_mag_a];
    p.b = m->r[R_mag_b];
    p.c = m->r[R_mag_c];
    p.d = m->r[R_mag_d];
    return p;
}

static double gap(const ModelData *m)
{
    const double d = m->r[R_sigma] / m->r[R_r_sigma];          /* Eq. 28 */
    const double dmax = m->r[R_delta_max];
    return d < 0.0 ? 0.0 : (d > dmax ? dmax : d);
}

void model_initialize(ModelData *m)
{
    const VsmMagParams p = mag_params(m);
    m->i[I_slip_count] = 0;
    m->i[I_pole_index] = (int32_t)vsm_mag_pole_index(&p, m->r[R_theta] - m->r[R_q]);
}

int model_validate(const ModelData *m, char *msg, size_t len)
{
    VsmParams vp;
    static const struct { int idx; const char *name; const char *why; } pos[] = {
        { R_M_link, "M_link", "link inertia, VSA-MC Eq. 12" },
        { R_B_motor, "B_motor", "motor inertia, VSA-MC Eq. 12" },
        { R_B_sigma, "B_sigma", "adjustment motor inertia, VSA-MC Eq. 29" },
        { R_r_sigma, "r_sigma", "screw ratio, VSA-MC Eq. 28" },
    };
    size_t k;
    for (k = 0; k < sizeof pos / sizeof pos[0]; ++k) {
        const double v = m->r[pos[k].idx];
        if (!(v > 0.0) || !isfinite(v)) {
            snprintf(msg, len, "%s must be > 0 (%s), got %g", pos[k].name, pos[k].why, v);
            return 1;
        }
    }
    if (!(m->r[R_delta_max] >= 0.0)) {
        snprintf(msg, len, "delta_max must be >= 0 (screw travel of the air gap, Eq. 9)");
        return 1;
    }
    vp.type = VSM_TYPE_MAGNETIC;
    vp.mag = mag_params(m);
    vp.gap_delta = 0.0;
    return vsm_validate(&vp, msg, len);
}

void model_evaluate(ModelData *m)
{
    const VsmMagParams p = mag_params(m);
    const double q = m->r[R_q], dq = m->r[R_dq];
    const double th = m->r[R_theta], dth = m->r[R_dtheta];
    const double phi = th - q;
    const int k = (int)m->i[I_pole_index];
    const double delta = gap(m);
    const VsmOut o = vsm_mag_eval(&p, delta, phi, k);
    const double tau_g = m->r[R_m_link] * m->r[R_g] * m->r[R_l_link] * sin(q);

    m->r[R_phi] = phi;
    m->r[R_tau_elastic] = o.tau;
    m->r[R_stiffness] = o.k;
    m->r[R_tau_max] = vsm_mag_tau_max(&p, delta);
    m->r[R_delta] = delta;
    m->r[R_phi_equiv] = vsm_mag_local_deflection(&p, phi, k);
    m->r[R_tau_gravity] = tau_g;
    m->r[R_z_slip] = vsm_mag_slip_indicator(&p, phi, k);

    m->r[R_der_q] = dq;
    m->r[R_der_dq] = (o.tau - tau_g + m->r[R_tau_ext] - m->r[R_D_link] * dq) / m->r[R_M_link];
    m->r[R_der_theta] = dth;
    m->r[R_der_dtheta] = (m->r[R_tau_m] - o.tau - m->r[R_D_motor] * dth) / m->r[R_B_motor];
    m->r[R_der_sigma] = m->r[R_dsigma];
    m->r[R_der_dsigma] = m->r[R_tau_sigma] / m->r[R_B_sigma];
}

bool model_event_update(ModelData *m)
{
    const VsmMagParams p = mag_params(m);
    const int k_old = (int)m->i[I_pole_index];
    const int k_new = vsm_mag_slip_update(&p, m->r[R_theta] - m->r[R_q], k_old);
    if (k_new != k_old) {
        m->i[I_slip_count] += (int32_t)abs(k_new - k_old);
        m->i[I_pole_index] = (int32_t)k_new;
    }
    model_evaluate(m);
    return false;
}
