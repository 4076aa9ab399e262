/* vsamc_adapter.c - the thin FMU adapter of the VSA-MC controller FMUs: maps the FMU variables
 * (firmware/controllers/Vsamc<Name>/manifest.toml with vsamc_variables.toml and
 * fmus/physics/vsm_magnetic_shape.toml) onto the structs of firmware/control/vsamc_controller.h and
 * calls vsamc_controller_step once per sample period.
 *
 * The controller mode (VSAMC_MODE_ESP or VSAMC_MODE_ESPI) is the manifest's constant
 * `configuration`; every other field of vsamc_params comes from an FMU parameter, converted to
 * float as the firmware stores it.  The only computation here is the conversion of an air-gap
 * reference (stiffness_ref = 1) into the stiffness it gives at zero deflection (VSA-MC Eqs. 9, 11,
 * vsamc_eval_stiffness0), which the library's PD turns back into the gap (Eq. 28).
 */
#include <stddef.h>
#include <stdio.h>

#include "ctl_common.h"
#include "safety.h"
#include "vsamc.h"
#include "vsamc_adapter.h"
#include "model_vars.h"

static VsamcAdapterMemory *memory(ModelData *m) { return (VsamcAdapterMemory *)m->opaque; }

static void fill_params(const ModelData *m, vsamc_params *p)
{
    vsamc_params_set_defaults(p);
    p->ts = (float)m->r[R_Ts];
    p->mode = m->i[I_configuration];
    p->traj_mode = m->i[I_traj_mode];
    p->stiffness_control = m->b[B_stiffness_control] ? 1 : 0;
    /* the controller's coupler model uses n only as Eq. 8's scale n/(2 pi): with 100 % at
       mag_full_pitch pole pitches that scale is (n / mag_full_pitch)/(2 pi) */
    p->n_poles = (float)(m->i[I_mag_n_poles] / m->r[R_mag_full_pitch]);
    p->tau_max_A = (float)m->r[R_mag_tau_max_a];
    p->gap_A = (float)m->r[R_mag_gap_A];
    p->delta_max = (float)m->r[R_delta_max];
    p->r_sigma = (float)m->r[R_r_sigma];
    p->mag_a = (float)m->r[R_mag_a];
    p->mag_b = (float)m->r[R_mag_b];
    p->mag_c = (float)m->r[R_mag_c];
    p->mag_d = (float)m->r[R_mag_d];
    p->M = (float)m->r[R_M_link];
    p->B = (float)m->r[R_B_motor];
    p->mgl = (float)(m->r[R_m_link] * m->r[R_g] * m->r[R_l_link]);
    p->K_p = (float)m->r[R_K_p];
    p->gamma_link = (float)m->r[R_gamma_link];
    p->gamma_motor = (float)m->r[R_gamma_motor];
    p->K_P_imp = (float)m->r[R_K_P_imp];
    p->K_D_imp = (float)m->r[R_K_D_imp];
    p->D_eta = (float)m->r[R_D_eta];
    p->B_sigma = (float)m->r[R_B_sigma];
    p->T_sigma = (float)m->r[R_T_sigma];
    p->gamma_sigma = (float)m->r[R_gamma_sigma];
    p->traj_t0 = (float)m->r[R_traj_t0];
    p->traj_T = (float)m->r[R_traj_T];
    p->traj_q0 = (float)m->r[R_traj_q0];
    p->traj_q1 = (float)m->r[R_traj_q1];
    p->tau_m_max = (float)m->r[R_tau_m_max];
    p->tau_sigma_max = (float)m->r[R_tau_sigma_max];
}

static void write_outputs(ModelData *m, const VsamcAdapterMemory *mem)
{
    const vsamc_outputs *o = &mem->out;
    m->r[R_tau_m] = (double)o->tau_m;
    m->r[R_tau_sigma] = (double)o->tau_sigma;
    m->b[B_enable] = o->enable != 0;
    m->r[R_q_ref] = (double)o->q_d;
    m->r[R_dq_ref] = (double)o->dq_d;
    m->r[R_ddq_ref] = (double)o->ddq_d;
    m->r[R_eta] = (double)o->eta;
    m->r[R_deta] = (double)o->deta;
    m->r[R_phi] = (double)o->phi;
    m->r[R_phi2] = (double)o->phi2;
    m->r[R_phi_equiv] = (double)mem->phi_equiv;
    m->r[R_S_0] = (double)o->stiffness;
    m->r[R_K_D] = (double)o->K_D;
    m->r[R_D] = (double)o->D;
    m->r[R_sigma_d] = (double)o->sigma_d;
    m->r[R_delta_d] = (double)(o->sigma_d / mem->params.r_sigma);
    m->i[I_faults] = (int32_t)o->faults;
    m->i[I_status] = (int32_t)o->status;
}

void model_initialize(ModelData *m)
{
    VsamcAdapterMemory *mem = memory(m);
    vsamc_outputs zero = {0};
    fill_params(m, &mem->params);
    vsamc_controller_init(&mem->state, &mem->params);
    mem->out = zero;   /* safe state (enable 0, zero torques) until the first sample */
    mem->out.status = SAFETY_STATUS_DISABLED;
    mem->phi_equiv = 0.0f;
}

int model_validate(const ModelData *m, char *msg, size_t len)
{
    vsamc_params p;
    int32_t code;
    fill_params(m, &p);
    if (m->i[I_mag_n_poles] % 2 != 0) {
        snprintf(msg, len, "mag_n_poles = %d must be even (n/2 pole pairs, VSA-MC Eq. 8)",
                 (int)m->i[I_mag_n_poles]);
        return 1;
    }
    if (!(m->r[R_mag_full_pitch] > 0.0 && m->r[R_mag_full_pitch] <= 1.0)) {
        snprintf(msg, len, "mag_full_pitch = %g must be in (0, 1] (100 %% deflection in pole pitches, "
                 "VSA-MC Eq. 8)", m->r[R_mag_full_pitch]);
        return 1;
    }
    code = vsamc_params_validate(&p);
    if (code != VSAMC_PARAM_OK) {
        snprintf(msg, len, "%s (vsamc_params_validate code %d; FMU names: M = M_link, B = B_motor, "
                 "n_poles = mag_n_poles, tau_max_A = mag_tau_max_a, gap_A = mag_gap_A)",
                 vsamc_params_describe(code), (int)code);
        return 1;
    }
    return 0;
}

/* the memory of a restored FMU state: its copy of the parameters valid (mode, trajectory
   and the coupler constants the step divides by) */
int model_validate_memory(const ModelData *m, char *msg, size_t len)
{
    const VsamcAdapterMemory *mem = (const VsamcAdapterMemory *)m->opaque;
    int32_t code = vsamc_params_validate(&mem->params);
    if (code != VSAMC_PARAM_OK) {
        snprintf(msg, len, "params: %s (vsamc_params_validate code %d)",
                 vsamc_params_describe(code), (int)code);
        return 1;
    }
    return 0;
}

void model_evaluate(ModelData *m) { write_outputs(m, memory(m)); }

bool model_event_update(ModelData *m)
{
    (void)m;
    return false;
}

void model_sample(ModelData *m)
{
    VsamcAdapterMemory *mem = memory(m);
    const vsamc_params *p = &mem->params;
    vsamc_inputs in;
    in.q = (float)m->r[R_q];
    in.dq = (float)m->r[R_dq];
    in.theta = (float)m->r[R_theta];
    in.dtheta = (float)m->r[R_dtheta];
    in.sigma = (float)m->r[R_sigma];
    in.dsigma = (float)m->r[R_dsigma];
    in.q_d = (float)m->r[R_q_d];
    in.dq_d = (float)m->r[R_dq_d];
    in.ddq_d = (float)m->r[R_ddq_d];
    if (m->i[I_stiffness_ref] == 1) {
        vsamc_coupler c;
        c.n_poles = p->n_poles; c.tau_max_A = p->tau_max_A; c.gap_A = p->gap_A;
        c.delta_max = p->delta_max; c.r_sigma = p->r_sigma;
        c.a = p->mag_a; c.b = p->mag_b; c.c = p->mag_c; c.d = p->mag_d;
        /* the gap set point as the stiffness it gives (Eqs. 9, 11); clamped to the screw travel */
        in.S_d = vsamc_eval_stiffness0(&c, (float)m->r[R_delta_d_in] * p->r_sigma);
    } else {
        in.S_d = (float)m->r[R_S_d];
    }
    vsamc_controller_step(&mem->state, p, &in, &mem->out);
    if (m->i[I_stiffness_ref] == 1 && p->stiffness_control
        && (m->r[R_delta_d_in] < 0.0 || m->r[R_delta_d_in] > (double)p->delta_max)) {
        mem->out.status |= SAFETY_STATUS_STIFFNESS_LIMIT;
    }
    mem->phi_equiv = mem->out.phi * p->n_poles / (2.0f * CTL_PI);
    write_outputs(m, mem);
}
