/* Board safety state machine (see safety.h for the fault codes). */
#include "due_safety.h"

void due_safety_limits_default(struct due_safety_limits *lim)
{
    /* Assumptions (not in the seeds):
     * - ADC window 16..4079: the RMB20 analog output spans 0..3.3 V over a turn, and the
     *   arm's range of motion maps well inside it with the Appendix C calibration
     *   (theta_p = 1.5201e-3 raw - 3.0754 gives -3.05..3.05 rad at the window edges);
     *   codes at the rails mean an open or shorted wire.
     * - link limits -1.75..1.75 rad (about +-100 degrees about hanging down), wider than
     *   every experiment of chapter 7;
     * - deflection bound 0.6 rad: the VSM's useful deflection is a fraction of that;
     * - I_max 5 A (Appendix C I_max, the ESCON set-up);
     * - HX711 timeout 250 ms: the SparkFun board samples at 10 Hz (RATE pin low) or
     *   80 Hz, so 2.5 sample periods at the slow rate. */
    lim->adc_min = 16u;
    lim->adc_max = 4079u;
    lim->theta_p_min = -1.75f;
    lim->theta_p_max = 1.75f;
    lim->deflection_max = 0.6f;
    lim->i_max = 5.0f;
    lim->loadcell_timeout_ms = 250u;
}

void due_safety_init(struct due_safety *s, int watchdog_reset, int controller_present)
{
    s->state = DUE_DISARMED;
    s->latched = 0u;
    s->active = 0u;
    s->controller_present = controller_present ? 1u : 0u;
    if (watchdog_reset) {
        s->latched = DUE_FAULT_WATCHDOG;
        s->state = DUE_FAULTED;
    }
}

static int finite_f(float x) { return (x == x) && x <= 3.4028235e38f && x >= -3.4028235e38f; }

uint16_t due_safety_check(struct due_safety *s, const struct due_safety_limits *lim,
                      const struct due_safety_inputs *in)
{
    uint16_t f = 0u;
    if (in->arm_adc < lim->adc_min || in->arm_adc > lim->adc_max) {
        f |= DUE_FAULT_ARM_ENCODER;
    }
    if (in->adc_timeout) {
        f |= DUE_FAULT_ADC_TIMEOUT;
    }
    if (in->qdec_error) {
        f |= DUE_FAULT_MOTOR_ENCODER;
    }
    if (!in->loadcell_valid || in->loadcell_age_ms > lim->loadcell_timeout_ms) {
        f |= DUE_FAULT_LOADCELL_TIMEOUT;
    }
    if (in->loadcell_raw >= 0x7FFFFF || in->loadcell_raw <= -0x800000) {
        f |= DUE_FAULT_LOADCELL_SAT;
    }
    if (in->overrun) {
        f |= DUE_FAULT_OVERRUN;
    }
    if (in->controller_fault) {
        f |= DUE_FAULT_CONTROLLER;
    }
    if (!s->controller_present) {
        f |= DUE_FAULT_NO_CONTROLLER;
    }
    if (!finite_f(in->outputs_sum) || !finite_f(in->theta_p) || !finite_f(in->theta_m_n) ||
        !finite_f(in->i_cmd)) {
        f |= DUE_FAULT_NOT_FINITE;
    } else {
        float d = in->theta_m_n - in->theta_p;
        if (d > lim->deflection_max || d < -lim->deflection_max) {
            f |= DUE_FAULT_MOTOR_ENCODER;
        }
        if (in->theta_p < lim->theta_p_min || in->theta_p > lim->theta_p_max ||
            in->i_cmd > lim->i_max || in->i_cmd < -lim->i_max) {
            f |= DUE_FAULT_LIMIT;
        }
    }
    s->active = f;
    /* NO_CONTROLLER only blocks arming; it is reported but never latched. */
    uint16_t latching = (uint16_t)(f & (uint16_t)~DUE_FAULT_NO_CONTROLLER);
    if (latching) {
        s->latched |= latching;
        s->state = DUE_FAULTED;
    }
    return f;
}

int due_safety_arm(struct due_safety *s)
{
    if (s->state != DUE_DISARMED || s->latched != 0u || s->active != 0u ||
        !s->controller_present) {
        return 0;
    }
    s->state = DUE_ARMED;
    return 1;
}

void due_safety_disarm(struct due_safety *s)
{
    if (s->state == DUE_ARMED) {
        s->state = DUE_DISARMED;
    }
}

int due_safety_clear(struct due_safety *s)
{
    if (s->state == DUE_ARMED) {
        return 0;
    }
    if ((s->active & (uint16_t)~DUE_FAULT_NO_CONTROLLER) != 0u) {
        return 0;
    }
    s->latched = 0u;
    s->state = DUE_DISARMED;
    return 1;
}

int due_safety_motor_enabled(const struct due_safety *s)
{
    return s->state == DUE_ARMED && s->latched == 0u;
}
