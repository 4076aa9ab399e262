/* exo_adapter.c - the thin FMU adapter of the exoskeleton controller FMUs: maps the FMU variables
 * (manifest firmware/controllers/<Name>/manifest.toml with exo_variables.toml) onto the structs of
 * firmware/control/exo_controller.h and calls the very functions the DUE control interrupt calls.
 *
 * The configuration is the manifest's constant `configuration` (an EXO_PRESET_*); the tunable
 * parameters of the FMU (M_a, B_a, G_a, advantage, tau_pay_hand, tau_pay_init, payload_gain,
 * ff_stiffness, lqri_G_p, gain set, the monitor limits theta_d_max and omega_m_max, input units,
 * Ts; reference = 1 selects theta_ref_ext as the high level) are written over the preset, in float, as the firmware stores them.  model_sample is the control
 * interrupt: raw counts (or calibrated values) in, duty/dir/enable/current out.
 */
#include <stddef.h>
#include <stdio.h>

#include "exo_adapter.h"
#include "model_vars.h"

static ExoAdapterMemory *memory(ModelData *m) { return (ExoAdapterMemory *)m->opaque; }

/* preset + the FMU's parameters */
static int32_t fill_params(const ModelData *m, exo_params *p)
{
    if (exo_params_set_preset(p, m->i[I_configuration]) != 0) return -1;
    p->ts = (float)m->r[R_Ts];
    p->input_units = m->i[I_input_units];
    p->gainset_id = m->i[I_gainset_id];
    p->M_a = (float)m->r[R_M_a];
    p->B_a = (float)m->r[R_B_a];
    p->G_a = (float)m->r[R_G_a];
    p->advantage = (float)m->r[R_advantage];
    p->tau_pay_hand = (float)m->r[R_tau_pay_hand];
    p->tau_pay_init = (float)m->r[R_tau_pay_init];
    p->lqri_G_p = (float)m->r[R_lqri_G_p];
    p->theta_d_max = (float)m->r[R_theta_d_max];
    p->omega_m_max = (float)m->r[R_omega_m_max];
    p->gain_update_every = m->i[I_gain_update_every];
    p->payload_gain = (float)m->r[R_payload_gain];
    p->ff_stiffness = m->i[I_ff_stiffness];
    if (m->i[I_reference] == 1) p->high_level = EXO_HIGH_EXTERNAL; /* theta_ref_ext */
    return 0;
}

static void write_outputs(ModelData *m, const exo_outputs *o)
{
    m->r[R_duty] = (double)o->duty;
    m->i[I_duty_counts] = o->duty_counts;
    m->b[B_dir] = o->dir != 0;
    m->b[B_enable] = o->enable != 0;
    m->r[R_i_cmd] = (double)o->i_cmd;
    m->r[R_u] = (double)o->u;
    m->r[R_theta_ref] = (double)o->theta_ref;
    m->r[R_omega_ref] = (double)o->omega_ref;
    m->r[R_theta_p] = (double)o->theta_p;
    m->r[R_omega_p] = (double)o->omega_p;
    m->r[R_theta_m] = (double)o->theta_m;
    m->r[R_omega_m] = (double)o->omega_m;
    m->r[R_theta_d] = (double)o->theta_d;
    m->r[R_tau_vsm] = (double)o->tau_vsm;
    m->r[R_k_vsm] = (double)o->k_vsm;
    m->r[R_tau_act] = (double)o->tau_act;
    m->r[R_tau_adm] = (double)o->tau_adm;
    m->r[R_tau_pay_hat] = (double)o->tau_pay_hat;
    m->r[R_k_sched] = (double)o->k_sched;
    m->r[R_K1] = (double)o->K[0];
    m->r[R_K2] = (double)o->K[1];
    m->r[R_K3] = (double)o->K[2];
    m->r[R_K4] = (double)o->K[3];
    m->r[R_K5] = (double)o->K[4];
    m->r[R_F] = (double)o->F;
    m->r[R_M_a_used] = (double)o->M_a;
    m->r[R_B_a_used] = (double)o->B_a;
    m->r[R_G_a_used] = (double)o->G_a;
    m->r[R_ekf_tau_pay] = (double)o->ekf_x[4];
    m->r[R_ekf_k_vsm] = (double)o->ekf_x[5];
    m->i[I_faults] = (int32_t)o->faults;
    m->i[I_status] = (int32_t)o->status;
}

void model_initialize(ModelData *m)
{
    ExoAdapterMemory *mem = memory(m);
    exo_outputs zero = {0};
    if (fill_params(m, &mem->params) != 0) return; /* rejected by model_validate */
    exo_controller_init(&mem->state, &mem->params);
    mem->out = zero;
    mem->out.duty = mem->params.duty_offset; /* safe state until the first sample */
}

int model_validate(const ModelData *m, char *msg, size_t len)
{
    exo_params p;
    int32_t code;
    if (fill_params(m, &p) != 0) {
        snprintf(msg, len, "configuration %d is not an exo_controller preset",
                 (int)m->i[I_configuration]);
        return 1;
    }
    code = exo_params_validate(&p);
    if (code != EXO_PARAM_OK) {
        snprintf(msg, len, "%s (exo_params_validate code %d)", exo_params_describe(code),
                 (int)code);
        return 1;
    }
    return 0;
}

static int check_window(const sensors_avgdiff *d, const char *name, char *msg, size_t len)
{
    if (d->window < 1 || d->window > SENSORS_AVG_MAX) {
        snprintf(msg, len, "state.%s.window = %d is outside 1..%d (the averaging window)", name,
                 (int)d->window, SENSORS_AVG_MAX);
        return 1;
    }
    return 0;
}

/* the memory of a restored FMU state: its copy of the parameters valid, the averaging windows
   and the gain-schedule phase inside their buffers */
int model_validate_memory(const ModelData *m, char *msg, size_t len)
{
    const ExoAdapterMemory *mem = (const ExoAdapterMemory *)m->opaque;
    const exo_params *p = &mem->params;
    int32_t code = exo_params_validate(p);
    if (code != EXO_PARAM_OK) {
        snprintf(msg, len, "params: %s (exo_params_validate code %d)", exo_params_describe(code),
                 (int)code);
        return 1;
    }
    if (check_window(&mem->state.arm_diff, "arm_diff", msg, len) ||
        check_window(&mem->state.motor_diff, "motor_diff", msg, len))
        return 1;
    if (mem->state.gain_phase < 0 || mem->state.gain_phase >= 1000) {
        snprintf(msg, len, "state.gain_phase = %d is outside 0..999 (gain_update_every - 1)",
                 (int)mem->state.gain_phase);
        return 1;
    }
    return 0;
}

void model_evaluate(ModelData *m) { write_outputs(m, &memory(m)->out); }

bool model_event_update(ModelData *m)
{
    (void)m;
    return false;
}

void model_sample(ModelData *m)
{
    ExoAdapterMemory *mem = memory(m);
    exo_inputs in;
    in.arm_encoder_raw = (float)m->r[R_arm_encoder_raw];
    in.motor_encoder_raw = (float)m->r[R_motor_encoder_raw];
    in.loadcell_raw = (float)m->r[R_loadcell_raw];
    in.theta_p = (float)m->r[R_theta_p_in];
    in.theta_m = (float)m->r[R_theta_m_in];
    in.tau_act = (float)m->r[R_tau_act_in];
    in.theta_ref_ext = (float)m->r[R_theta_ref_ext];
    exo_controller_step(&mem->state, &mem->params, &in, &mem->out);
    write_outputs(m, &mem->out);
}
