/* Board-only build (no firmware/control yet): the control step converts the raw readings
 * with the Appendix C calibrations, which the sensor bring-up telemetry shows, and keeps
 * the motor disabled.  due_control_present() = 0 makes the safety layer refuse arming
 * (DUE_FAULT_NO_CONTROLLER). */
#include "due_control.h"

#include <string.h>

const uint32_t due_hal_in_size = sizeof(struct due_hal_in);
const uint32_t due_hal_out_size = sizeof(struct due_hal_out);
const uint32_t due_params_size = sizeof(struct due_params);

int due_control_present(void) { return 0; }
uint32_t due_control_mode_count(void) { return 1u; }

void due_control_default_params(struct due_params *p)
{
    /* Appendix C: M_a = 0.06, B_a = 3, G_a = 1, advantage 2. */
    p->m_a = 0.06f;
    p->b_a = 3.0f;
    p->g_a = 1.0f;
    p->advantage = 2.0f;
    p->mode = 0u;
}

int due_control_init(struct due_params *p, float ts) { return p->mode == 0u && ts > 0.0f; }
int due_control_set_params(const struct due_params *p) { return p->mode == 0u; }

void due_control_step(const struct due_hal_in *in, struct due_hal_out *out)
{
    memset(out, 0, sizeof *out);
    /* Appendix C: theta_p = 1.5201e-3 raw - 3.0754; theta_m = -1.8021e-3 raw + 2.1791 (motor angle
     * after the planetary gear), theta_m/n with n = 270 the link-side angle (Eq. 6.4). */
    out->theta_p = 1.5201e-3f * (float)in->arm_adc - 3.0754f;
    out->theta_m_n = (-1.8021e-3f * (float)in->motor_counts + 2.1791f) / 270.0f;
    out->theta_ref = out->theta_p;
    out->duty = 409u; /* trunc(0.1 * 4095): zero current, Eq. 6.2 */
    out->dir = 1u;
    out->enable = 0u;
}
