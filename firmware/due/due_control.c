/* The firmware's control step on firmware/control (exo_controller.h).
 *
 * Mode m (0..7) is the controller preset m + 1 of exo_controller.h:
 *   0 GS-LQR + constant admittance      4 LQRI + constant admittance
 *   1 GS-LQR + adaptive admittance      5 sensorless (tau_act from tau_vsm)
 *   2 GS-LQR + modified interaction     6 GS-LQR + constant admittance, EKF estimates
 *   3 low impedance (advantage 0)       7 position control (theta_ref_ext = 0 here)
 * Inputs are the raw counts (EXO_INPUT_RAW): the calibrations are the library's, the
 * same the controller FMUs apply.  One controller instance, owned by this file (the
 * board has one motor).
 */
#include "due_control.h"

#include <string.h>

#include "due_config.h"
#include "exo_controller.h"

const uint32_t due_hal_in_size = sizeof(struct due_hal_in);
const uint32_t due_hal_out_size = sizeof(struct due_hal_out);
const uint32_t due_params_size = sizeof(struct due_params);

#define MODE_COUNT 8u

static exo_params P;
static exo_state S;

int due_control_present(void) { return 1; }
uint32_t due_control_mode_count(void) { return MODE_COUNT; }

void due_control_default_params(struct due_params *p)
{
    exo_params d;
    (void)exo_params_set_preset(&d, EXO_PRESET_GSLQR_CONSTANT);
    p->m_a = d.M_a;
    p->b_a = d.B_a;
    p->g_a = d.G_a;
    p->advantage = d.advantage;
    p->mode = 0u;
}

int due_control_init(struct due_params *p, float ts)
{
    exo_params q;
    if (p->mode >= MODE_COUNT || exo_params_set_preset(&q, (int32_t)p->mode + 1) != 0) {
        return 0;
    }
    q.ts = ts;
    q.input_units = EXO_INPUT_RAW;
    q.gain_update_every = DUE_GAIN_UPDATE_EVERY;
    if (exo_params_validate(&q) != EXO_PARAM_OK) {
        return 0;
    }
    P = q;
    exo_controller_init(&S, &P);
    p->m_a = P.M_a;
    p->b_a = P.B_a;
    p->g_a = P.G_a;
    p->advantage = P.advantage;
    return 1;
}

int due_control_set_params(const struct due_params *p)
{
    exo_params q = P;
    q.M_a = p->m_a;
    q.B_a = p->b_a;
    q.G_a = p->g_a;
    q.advantage = p->advantage;
    if (exo_params_validate(&q) != EXO_PARAM_OK) {
        return 0;
    }
    P = q;
    return 1;
}

void due_control_step(const struct due_hal_in *in, struct due_hal_out *out)
{
    exo_inputs x;
    exo_outputs y;
    memset(&x, 0, sizeof x);
    x.arm_encoder_raw = (float)in->arm_adc;
    x.motor_encoder_raw = (float)in->motor_counts;
    x.loadcell_raw = (float)in->loadcell_raw;
    exo_controller_step(&S, &P, &x, &y);
    out->i_cmd = y.i_cmd;
    out->theta_p = y.theta_p;
    out->theta_m_n = y.theta_m / P.n_gear;
    out->theta_ref = y.theta_ref;
    out->dtheta_p = y.omega_p;
    out->dtheta_m = y.omega_m;
    out->tau_act = y.tau_act;
    out->tau_vsm = y.tau_vsm;
    out->k_vsm = y.k_vsm;
    out->tau_pay = y.tau_pay_hat;
    out->faults = y.faults;
    out->duty = (uint16_t)(y.duty_counts < 0 ? 0 : (y.duty_counts > 4095 ? 4095 : y.duty_counts));
    out->dir = (uint8_t)(y.dir ? 1u : 0u);
    out->enable = (uint8_t)(y.enable ? 1u : 0u);
}
