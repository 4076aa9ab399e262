/* exo_controller.c - see exo_controller.h. */
#include "exo_controller.h"

#include <math.h>

#include "ctl_common.h"
#include "gainsched.h"
#include "gainsets.h"
#include "output_stage.h"
#include "safety.h"
#include "vsmctl.h"

void exo_params_set_defaults(exo_params *p)
{
    p->ts = 0.001f;
    p->input_units = EXO_INPUT_RAW;
    p->low_level = EXO_LOW_GSLQR;
    p->high_level = EXO_HIGH_CONSTANT;
    p->estimator = EXO_EST_INCREMENTAL;
    p->tau_act_source = EXO_TAU_SENSOR;
    p->gainset_id = 1;
    p->admittance_method = ADMITTANCE_TUSTIN;

    p->arm_gain = 1.5201e-3f;      /* Appendix C (Eq. 6.3: 0.001564) */
    p->arm_offset = -3.0754f;      /* Appendix C (Eq. 6.3: -3.131) */
    p->motor_gain = -1.8021e-3f;   /* Appendix C (Eq. 6.5: -0.001802) */
    p->motor_offset = 2.1791f;     /* Appendix C (Eq. 6.5: 2.179) */
    p->loadcell_gain = 4.626e-5f;  /* Eq. 6.6 */
    p->loadcell_offset = 0.2458f;  /* Eq. 6.6 */
    p->arm_ewma_alpha = 0.1f;      /* Appendix C pendulumfilter(0.1) */
    p->arm_avg_window = 8;         /* Appendix C dd[8] */
    p->motor_avg_window = 2;       /* Appendix C motordd[2] */
    p->arm_raw_min = 0.0f;
    p->arm_raw_max = 4095.0f;      /* 12-bit ADC */
    p->loadcell_raw_abs_max = 8388607.0f; /* 24-bit HX711 */

    p->n_gear = 270.0f;            /* Table 3.4, Appendix C */
    p->eta_g = 0.65f;              /* Appendix C */
    p->k_t = 0.0281f;              /* section 6.1.2 */
    p->vsm_c3 = 15.13f;            /* Eq. 3.10 */
    p->vsm_c2 = 2.319e-16f;
    p->vsm_c1 = 1.596f;
    p->vsm_c0 = -5.151e-17f;
    p->J_p = 0.0013f;              /* Table 3.4 */
    p->B_link = 0.012f;            /* B_vsm + B_p, Table 3.4 */
    p->J_tot = 1.5702e-6f;         /* Table 3.4 */
    p->B_motor = 1.86e-5f + 0.65f / (270.0f * 270.0f) * 0.012f; /* B_m + beta B_vsm */

    p->payload_gain = 0.05f;       /* Appendix C */
    p->payload_sin_min = 0.1f;     /* assumption: Eq. 4.20 guard */
    p->tau_pay_init = 0.0f;

    p->M_a = 0.06f;                /* Appendix C Ma */
    p->B_a = 3.0f;                 /* Appendix C Ba */
    p->G_a = 1.0f;                 /* Appendix C Ga (set to 1 in the interrupt) */
    p->advantage = 0.5f;           /* section 5.1.3 */
    p->tau_pay_hand = 0.0f;
    p->M_a_min = 0.001f;           /* Table 5.1 */
    p->M_a_max = 0.1f;             /* Table 5.1 */
    p->G_a_min = 0.0f;
    p->G_a_max = 10.0f;            /* Eq. 5.6 */
    p->tau_arm = 0.07493f * 9.82f * 0.2f; /* m_p g l_p, Table 3.4 */

    p->lqri_K[0] = 0.0046f;        /* Appendix C K_lqri */
    p->lqri_K[1] = 0.0988f;
    p->lqri_K[2] = 0.0002f;
    p->lqri_K[3] = 0.0085f + 0.02f * 3.0f;
    p->lqri_K[4] = -60.6228f / 2.5f;
    p->lqri_G_p = 0.2f * 9.82f * 0.2165f; /* Appendix C kgg (MM = 0) */
    p->lqri_k_L = 35.0f;           /* Appendix C k_l */

    /* EKF tuning: assumptions (the thesis gives no values) */
    p->ekf_q[0] = 1e-2f; p->ekf_q[1] = 1e-8f; p->ekf_q[2] = 1e2f;
    p->ekf_q[3] = 1e-6f; p->ekf_q[4] = 1e-5f; p->ekf_q[5] = 1e-4f;
    p->ekf_r[0] = 1e-6f; p->ekf_r[1] = 1e-6f;
    p->ekf_p0[0] = 1.0f; p->ekf_p0[1] = 1e-4f; p->ekf_p0[2] = 1e2f;
    p->ekf_p0[3] = 1e-2f; p->ekf_p0[4] = 1.0f; p->ekf_p0[5] = 1.0f;
    p->ekf_k0 = 1.596f;
    p->ekf_tau_pay_max = 20.0f;
    p->ekf_k_min = 0.5f;
    p->ekf_k_max = 60.0f;

    p->I_max = 5.0f;               /* Appendix C */
    p->duty_offset = 0.1f;         /* section 6.1.2 */
    p->pwm_full_scale = 4095.0f;   /* Appendix C */
    p->duty_clamp = 4030.0f;       /* Appendix C */

    p->theta_p_min = -1.0f;        /* assumption */
    p->theta_p_max = 3.0f;         /* assumption */
    p->theta_d_max = 0.8f;         /* assumption */
    p->tau_act_max = 16.0f;        /* load cell 100 N x 0.16 m */
    p->omega_p_max = 20.0f;        /* assumption */
    p->omega_m_max = 1600.0f;      /* ~15000 rpm (Appendix C comment) */

    p->gain_update_every = 1;      /* every sample; the DUE firmware sets its own (due_config.h) */
    p->ff_stiffness = EXO_FF_TANGENT; /* Appendix C: K_tot */
}

int32_t exo_params_set_preset(exo_params *p, int32_t preset)
{
    exo_params_set_defaults(p);
    switch (preset) {
    case EXO_PRESET_GSLQR_CONSTANT:
        break;
    case EXO_PRESET_GSLQR_ADAPTIVE:
        p->high_level = EXO_HIGH_ADAPTIVE;
        p->advantage = 0.5f;
        break;
    case EXO_PRESET_GSLQR_MODIFIED:
        p->high_level = EXO_HIGH_MODIFIED;
        p->advantage = 0.73f;                                   /* section 7.3.3 */
        p->G_a = 1.0f;
        p->tau_pay_hand = 2.2f * 9.82f * 0.3f + 1.2f * 9.82f * 0.15f; /* Appendix C Kpay */
        break;
    case EXO_PRESET_LOW_IMPEDANCE:
        p->high_level = EXO_HIGH_ADAPTIVE;
        p->advantage = 0.0f;                                    /* section 7.3.2 */
        break;
    case EXO_PRESET_LQRI:
        p->low_level = EXO_LOW_LQRI;
        break;
    case EXO_PRESET_SENSORLESS:
        p->high_level = EXO_HIGH_MODIFIED;
        p->tau_act_source = EXO_TAU_SENSORLESS;
        p->advantage = 0.3f;                                    /* section 5.2.2 */
        p->M_a = 0.01f; p->B_a = 2.0f; p->G_a = 0.0f;           /* Eq. 5.17 */
        p->tau_pay_hand = 2.0f * 9.82f * 0.185f;                /* 2 kg in the hand (5.2.2), l_M assumed */
        break;
    case EXO_PRESET_EKF:
        p->estimator = EXO_EST_EKF;
        break;
    case EXO_PRESET_POSITION:
        p->high_level = EXO_HIGH_EXTERNAL;
        break;
    default:
        return -1;
    }
    return 0;
}

const char *exo_params_describe(int32_t code)
{
    switch (code) {
    case EXO_PARAM_OK: return "parameters valid";
    case EXO_PARAM_TS: return "sample period ts must be finite and in (0, 0.1] s";
    case EXO_PARAM_MODE: return "unknown input_units, low_level, high_level, estimator, tau_act_source, admittance_method or ff_stiffness";
    case EXO_PARAM_GAINSET: return "gainset_id names no compiled-in gain set";
    case EXO_PARAM_CALIBRATION: return "sensor calibration gains must be non-zero and raw ranges ordered";
    case EXO_PARAM_FILTER: return "arm_ewma_alpha must be in (0, 1] and averaging windows in 1..16";
    case EXO_PARAM_MODEL: return "n_gear, k_t, J_p, J_tot must be > 0; eta_g in (0, 1]; B_link, B_motor >= 0; vsm_c1 > 0";
    case EXO_PARAM_PAYLOAD: return "payload_gain must be in [0, 1] and payload_sin_min in (0, 1)";
    case EXO_PARAM_ADMITTANCE: return "admittance needs M_a >= 0 (> 0 for the Euler method), B_a >= 0, G_a >= 0, 0 < M_a_min <= M_a_max, 0 <= G_a_min <= G_a_max";
    case EXO_PARAM_ADVANTAGE: return "advantage must be in [0, 1] and tau_pay_hand >= 0";
    case EXO_PARAM_LQRI: return "LQRI needs lqri_k_L > 0";
    case EXO_PARAM_EKF: return "EKF variances must be > 0 (q >= 0) and 0 < ekf_k_min <= ekf_k0 <= ekf_k_max, ekf_tau_pay_max > 0";
    case EXO_PARAM_OUTPUT: return "output stage needs I_max > 0, duty_offset in [0, 1), pwm_full_scale >= 1, duty_offset*pwm_full_scale < duty_clamp <= pwm_full_scale";
    case EXO_PARAM_LIMITS: return "safety limits must be ordered and positive";
    case EXO_PARAM_NONFINITE: return "a parameter is NaN or infinite";
    case EXO_PARAM_SCHEDULE_RATE: return "gain_update_every must be in 1..1000 samples";
    default: return "unknown parameter error";
    }
}

int32_t exo_params_validate(const exo_params *p)
{
    int32_t i;
    /* every float field must be finite: check them one by one */
    const float vals[] = {
        p->ts, p->arm_gain, p->arm_offset, p->motor_gain, p->motor_offset, p->loadcell_gain,
        p->loadcell_offset, p->arm_ewma_alpha, p->arm_raw_min, p->arm_raw_max, p->loadcell_raw_abs_max,
        p->n_gear, p->eta_g, p->k_t, p->vsm_c3, p->vsm_c2, p->vsm_c1, p->vsm_c0, p->J_p, p->B_link,
        p->J_tot, p->B_motor, p->payload_gain, p->payload_sin_min, p->tau_pay_init, p->M_a, p->B_a,
        p->G_a, p->advantage, p->tau_pay_hand, p->M_a_min, p->M_a_max, p->G_a_min, p->G_a_max,
        p->tau_arm, p->lqri_K[0], p->lqri_K[1], p->lqri_K[2], p->lqri_K[3], p->lqri_K[4],
        p->lqri_G_p, p->lqri_k_L, p->ekf_q[0], p->ekf_q[1], p->ekf_q[2], p->ekf_q[3], p->ekf_q[4],
        p->ekf_q[5], p->ekf_r[0], p->ekf_r[1], p->ekf_p0[0], p->ekf_p0[1], p->ekf_p0[2],
        p->ekf_p0[3], p->ekf_p0[4], p->ekf_p0[5], p->ekf_k0, p->ekf_tau_pay_max, p->ekf_k_min,
        p->ekf_k_max, p->I_max, p->duty_offset, p->pwm_full_scale, p->duty_clamp, p->theta_p_min,
        p->theta_p_max, p->theta_d_max, p->tau_act_max, p->omega_p_max, p->omega_m_max};
    if (!ctl_check_all_finite(vals, (int)(sizeof vals / sizeof vals[0]))) {
        return EXO_PARAM_NONFINITE;
    }
    if (!(p->ts > 0.0f && p->ts <= 0.1f)) {
        return EXO_PARAM_TS;
    }
    if ((p->input_units != EXO_INPUT_RAW && p->input_units != EXO_INPUT_ENGINEERING)
        || (p->low_level != EXO_LOW_GSLQR && p->low_level != EXO_LOW_LQRI)
        || p->high_level < EXO_HIGH_EXTERNAL || p->high_level > EXO_HIGH_MODIFIED
        || p->estimator < EXO_EST_INCREMENTAL || p->estimator > EXO_EST_EKF
        || (p->tau_act_source != EXO_TAU_SENSOR && p->tau_act_source != EXO_TAU_SENSORLESS)
        || (p->admittance_method != ADMITTANCE_TUSTIN && p->admittance_method != ADMITTANCE_EULER)) {
        return EXO_PARAM_MODE;
    }
    if (p->low_level == EXO_LOW_GSLQR && gainsets_find(p->gainset_id) == (const gainsched_set *)0) {
        return EXO_PARAM_GAINSET;
    }
    if (p->arm_gain == 0.0f || p->motor_gain == 0.0f || p->loadcell_gain == 0.0f
        || !(p->arm_raw_min < p->arm_raw_max) || !(p->loadcell_raw_abs_max > 0.0f)) {
        return EXO_PARAM_CALIBRATION;
    }
    if (!(p->arm_ewma_alpha > 0.0f && p->arm_ewma_alpha <= 1.0f)
        || p->arm_avg_window < 1 || p->arm_avg_window > SENSORS_AVG_MAX
        || p->motor_avg_window < 1 || p->motor_avg_window > SENSORS_AVG_MAX) {
        return EXO_PARAM_FILTER;
    }
    if (!(p->n_gear > 0.0f) || !(p->k_t > 0.0f) || !(p->J_p > 0.0f) || !(p->J_tot > 0.0f)
        || !(p->eta_g > 0.0f && p->eta_g <= 1.0f) || p->B_link < 0.0f || p->B_motor < 0.0f
        || !(p->vsm_c1 > 0.0f)) {
        return EXO_PARAM_MODEL;
    }
    if (!(p->payload_gain >= 0.0f && p->payload_gain <= 1.0f)
        || !(p->payload_sin_min > 0.0f && p->payload_sin_min < 1.0f)) {
        return EXO_PARAM_PAYLOAD;
    }
    if (p->M_a < 0.0f || p->B_a < 0.0f || p->G_a < 0.0f
        || !(p->M_a + 0.5f * p->ts * p->B_a + 0.25f * p->ts * p->ts * p->G_a > 0.0f)
        || (p->admittance_method == ADMITTANCE_EULER && !(p->M_a > 0.0f))
        || !(p->M_a_min > 0.0f && p->M_a_min <= p->M_a_max)
        || !(p->G_a_min >= 0.0f && p->G_a_min <= p->G_a_max)) {
        return EXO_PARAM_ADMITTANCE;
    }
    if (!(p->advantage >= 0.0f && p->advantage <= 1.0f) || p->tau_pay_hand < 0.0f) {
        return EXO_PARAM_ADVANTAGE;
    }
    if (p->low_level == EXO_LOW_LQRI && !(p->lqri_k_L > 0.0f)) {
        return EXO_PARAM_LQRI;
    }
    for (i = 0; i < 6; ++i) {
        if (p->ekf_q[i] < 0.0f || !(p->ekf_p0[i] > 0.0f)) {
            return EXO_PARAM_EKF;
        }
    }
    if (!(p->ekf_r[0] > 0.0f) || !(p->ekf_r[1] > 0.0f) || !(p->ekf_k_min > 0.0f)
        || !(p->ekf_k_min <= p->ekf_k0 && p->ekf_k0 <= p->ekf_k_max) || !(p->ekf_tau_pay_max > 0.0f)) {
        return EXO_PARAM_EKF;
    }
    if (!(p->I_max > 0.0f) || !(p->duty_offset >= 0.0f && p->duty_offset < 1.0f)
        || !(p->pwm_full_scale >= 1.0f)
        || !(p->duty_offset * p->pwm_full_scale < p->duty_clamp && p->duty_clamp <= p->pwm_full_scale)) {
        return EXO_PARAM_OUTPUT;
    }
    if (!(p->theta_p_min < p->theta_p_max) || !(p->theta_d_max > 0.0f) || !(p->tau_act_max > 0.0f)
        || !(p->omega_p_max > 0.0f) || !(p->omega_m_max > 0.0f)) {
        return EXO_PARAM_LIMITS;
    }
    if (p->gain_update_every < 1 || p->gain_update_every > 1000) {
        return EXO_PARAM_SCHEDULE_RATE;
    }
    if (p->ff_stiffness != EXO_FF_TANGENT && p->ff_stiffness != EXO_FF_SECANT) {
        return EXO_PARAM_MODE;
    }
    return EXO_PARAM_OK;
}

void exo_controller_init(exo_state *s, const exo_params *p)
{
    float x0[EKF_NX] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    int32_t i;
    s->initialised = 1;
    s->started = 0;
    s->faults = (exo_params_validate(p) == EXO_PARAM_OK) ? 0u : SAFETY_FAULT_PARAMS;
    sensors_init_ewma(&s->arm_ewma, p->arm_ewma_alpha);
    sensors_init_avgdiff(&s->arm_diff, p->arm_avg_window);
    sensors_init_avgdiff(&s->motor_diff, p->motor_avg_window);
    payload_init_incremental(&s->pay_inc, p->tau_pay_init);
    s->tau_pay_static = p->tau_pay_init;
    admittance_init(&s->adm, p->admittance_method, 0.0f, 0.0f);
    lqri_init(&s->lqri);
    x0[4] = p->tau_pay_init;
    x0[5] = p->ekf_k0;
    ekf_init(&s->ekf, x0, p->ekf_p0);
    s->i_prev = 0.0f;
    for (i = 0; i < 4; ++i) {
        s->K_held[i] = 0.0f;
    }
    s->F_held = 0.0f;
    s->gain_phase = 0;
    s->gains_valid = 0;
}

static void exo_fill_safe(const exo_params *p, exo_outputs *out)
{
    output_params op;
    output_command oc;
    op.I_max = p->I_max;
    op.duty_offset = p->duty_offset;
    op.full_scale = p->pwm_full_scale;
    op.duty_clamp = p->duty_clamp;
    output_set_safe(&op, &oc);
    out->duty = oc.duty;
    out->duty_counts = oc.duty_counts;
    out->dir = oc.dir;
    out->enable = 0;
    out->i_cmd = 0.0f;
}

/* ---- the stages of exo_controller_step, in the order it runs them -------------------------
 * Each is static with one caller, so the compiler inlines it.  A stage writes the observable
 * signals it produces into 'out' (exo_controller.h); later stages get what they need as
 * arguments. */

/* ---- 1. HAL inputs -> engineering units (section 6.3) ----
 * Raw counts are range-checked and calibrated, engineering inputs taken as they are; both,
 * and the external reference when it is used, must be finite.  Returns the input faults. */
static uint32_t exo_convert_inputs(const exo_params *p, const exo_inputs *in, float *theta_p_raw,
                                   float *theta_m, float *tau_meas)
{
    uint32_t faults = 0u;
    if (p->input_units == EXO_INPUT_RAW) {
        const float raw[3] = {in->arm_encoder_raw, in->motor_encoder_raw, in->loadcell_raw};
        sensors_calibration c;
        faults |= safety_check_finite(raw, 3, SAFETY_FAULT_INPUT_NONFINITE);
        faults |= safety_check_range(in->arm_encoder_raw, p->arm_raw_min, p->arm_raw_max,
                                     SAFETY_FAULT_RAW_RANGE);
        faults |= safety_check_abs(in->loadcell_raw, p->loadcell_raw_abs_max, SAFETY_FAULT_RAW_RANGE);
        c.gain = p->arm_gain; c.offset = p->arm_offset;
        *theta_p_raw = sensors_apply_calibration(&c, in->arm_encoder_raw);
        c.gain = p->motor_gain; c.offset = p->motor_offset;
        *theta_m = sensors_apply_calibration(&c, in->motor_encoder_raw);
        c.gain = p->loadcell_gain; c.offset = p->loadcell_offset;
        *tau_meas = sensors_apply_calibration(&c, in->loadcell_raw);
    } else {
        const float eng[3] = {in->theta_p, in->theta_m, in->tau_act};
        faults |= safety_check_finite(eng, 3, SAFETY_FAULT_INPUT_NONFINITE);
        *theta_p_raw = in->theta_p;
        *theta_m = in->theta_m;
        *tau_meas = in->tau_act;
    }
    if (p->high_level == EXO_HIGH_EXTERNAL) {
        faults |= safety_check_finite(&in->theta_ref_ext, 1, SAFETY_FAULT_INPUT_NONFINITE);
    }
    return faults;
}

/* ---- 2. filters and velocity estimates (Appendix C) ----
 * EWMA of the arm angle, averaged differences of the filtered arm and the motor angle. */
static void exo_filter_sensors(exo_state *s, const exo_params *p, float theta_p_raw, float theta_m,
                               float *theta_p, float *omega_p, float *omega_m)
{
    *theta_p = sensors_update_ewma(&s->arm_ewma, theta_p_raw);
    *omega_p = sensors_update_avgdiff(&s->arm_diff, *theta_p, p->ts, (float *)0);
    *omega_m = sensors_update_avgdiff(&s->motor_diff, theta_m, p->ts, (float *)0);
}

/* ---- 3. VSM model (Eqs. 4.15, 3.10, 3.11) ----
 * Deflection, spring torque and stiffness into out->theta_d, tau_vsm, k_vsm. */
static void exo_vsm_model(const exo_params *p, float theta_m, float theta_p, exo_outputs *out)
{
    vsmctl_params vp;
    vp.c3 = p->vsm_c3; vp.c2 = p->vsm_c2; vp.c1 = p->vsm_c1; vp.c0 = p->vsm_c0;
    out->theta_d = vsmctl_compute_deflection(theta_m, theta_p, p->n_gear);
    out->tau_vsm = vsmctl_eval_torque(&vp, out->theta_d);
    out->k_vsm = vsmctl_eval_stiffness(&vp, out->theta_d);
}

/* ---- 4. plausibility ----
 * Arm angle, deflection, measured interaction torque and speeds against the safety limits;
 * returns the faults found. */
static uint32_t exo_check_plausibility(const exo_params *p, float theta_p_raw, float theta_d,
                                       float tau_meas, float omega_p, float omega_m)
{
    uint32_t faults = 0u;
    faults |= safety_check_range(theta_p_raw, p->theta_p_min, p->theta_p_max, SAFETY_FAULT_ARM_RANGE);
    faults |= safety_check_abs(theta_d, p->theta_d_max, SAFETY_FAULT_DEFLECTION);
    faults |= safety_check_abs(tau_meas, p->tau_act_max, SAFETY_FAULT_INTERACTION);
    faults |= safety_check_abs(omega_p, p->omega_p_max, SAFETY_FAULT_SPEED);
    faults |= safety_check_abs(omega_m, p->omega_m_max, SAFETY_FAULT_SPEED);
    return faults;
}

/* ---- 5. interaction torque (sensor or sensorless, sections 5.2, 7.4) ---- */
static float exo_interaction_torque(const exo_params *p, float tau_meas, float theta_p, float tau_vsm)
{
    return (p->tau_act_source == EXO_TAU_SENSORLESS)
               ? admittance_estimate_interaction(tau_vsm, theta_p, p->tau_arm)
               : tau_meas;
}

/* ---- 6. estimation (section 4.3, Appendix C, EKF) ---- */

/* EKF: state, payload torque and stiffness from the unfiltered angles (the first sample
 * only sets the angles).  Its state replaces x, its payload torque and stiffness go into
 * out->tau_pay_hat and out->k_sched; returns SAFETY_FAULT_ESTIMATOR when it is unhealthy. */
static uint32_t exo_estimate_ekf(exo_state *s, const exo_params *p, float beta, float theta_p_raw,
                                 float theta_m, float tau_act, float x[4], exo_outputs *out)
{
    ekf_params ep;
    uint32_t faults = 0u;
    int32_t i;
    ep.J_p = p->J_p; ep.B_link = p->B_link; ep.J_tot = p->J_tot; ep.B_motor = p->B_motor;
    ep.n_gear = p->n_gear; ep.beta = beta; ep.k_t = p->k_t;
    for (i = 0; i < 6; ++i) {
        ep.q[i] = p->ekf_q[i];
    }
    ep.r[0] = p->ekf_r[0]; ep.r[1] = p->ekf_r[1];
    ep.tau_pay_max = p->ekf_tau_pay_max; ep.k_min = p->ekf_k_min; ep.k_max = p->ekf_k_max;
    if (!s->started) {
        s->ekf.x[1] = theta_p_raw;
        s->ekf.x[3] = theta_m;
    } else {
        ekf_predict(&s->ekf, &ep, s->i_prev, tau_act, p->ts);
    }
    (void)ekf_update(&s->ekf, &ep, theta_p_raw, theta_m);
    if (!ekf_check_health(&s->ekf)) {
        faults |= SAFETY_FAULT_ESTIMATOR;
    }
    x[0] = s->ekf.x[0]; x[1] = s->ekf.x[1]; x[2] = s->ekf.x[2]; x[3] = s->ekf.x[3];
    out->tau_pay_hat = s->ekf.x[4];
    out->k_sched = s->ekf.x[5];
    return faults;
}

/* Static payload estimate (Eq. 4.20), held where |sin theta_p| < payload_sin_min. */
static float exo_estimate_payload_static(exo_state *s, const exo_params *p, float theta_p,
                                         float tau_vsm, uint32_t *status)
{
    int32_t guarded = 0;
    s->tau_pay_static = payload_estimate_static(tau_vsm, theta_p, p->payload_sin_min,
                                                s->tau_pay_static, &guarded);
    if (guarded) {
        *status |= SAFETY_STATUS_PAYLOAD_GUARD;
    }
    return s->tau_pay_static;
}

/* Appendix C's update, frozen where |sin theta_p| < payload_sin_min (not observable there,
   else it winds up without bound) and clamped to [0, x_max of the gain set's domain] */
static float exo_estimate_payload_incremental(exo_state *s, const exo_params *p,
                                              const gainsched_set *set, float theta_p,
                                              float tau_vsm, uint32_t *status)
{
    const float tau_max = (set != (const gainsched_set *)0) ? set->x_max : (float)INFINITY;
    int32_t frozen = 0;
    const float tau_pay_hat = payload_update_incremental_bounded(&s->pay_inc, tau_vsm, theta_p,
                                                                 p->payload_gain, p->payload_sin_min,
                                                                 tau_max, &frozen);
    if (frozen) {
        *status |= SAFETY_STATUS_PAYLOAD_GUARD;
    }
    return tau_pay_hat;
}

/* The scheduling variables out->tau_pay_hat and out->k_sched (the model stiffness unless the
 * EKF estimates it) and out->ekf_x from the estimator chosen; returns its faults. */
static uint32_t exo_estimate(exo_state *s, const exo_params *p, const gainsched_set *set, float beta,
                             float theta_p_raw, float theta_m, float theta_p, float tau_act,
                             float x[4], uint32_t *status, exo_outputs *out)
{
    uint32_t faults = 0u;
    int32_t i;
    out->k_sched = out->k_vsm;
    if (p->estimator == EXO_EST_EKF) {
        faults = exo_estimate_ekf(s, p, beta, theta_p_raw, theta_m, tau_act, x, out);
    } else if (p->estimator == EXO_EST_STATIC) {
        out->tau_pay_hat = exo_estimate_payload_static(s, p, theta_p, out->tau_vsm, status);
    } else {
        out->tau_pay_hat = exo_estimate_payload_incremental(s, p, set, theta_p, out->tau_vsm, status);
    }
    for (i = 0; i < 6; ++i) {
        out->ekf_x[i] = (p->estimator == EXO_EST_EKF) ? s->ekf.x[i] : 0.0f;
    }
    return faults;
}

/* ---- 7. high level: reference (chapter 5) ----
 * The position reference of the high level chosen: external, or the admittance model with
 * constant, adapted or modified parameters.  Returns theta_ref; the admittance input and
 * parameters used go into out->tau_adm, M_a, B_a, G_a. */
static float exo_reference(exo_state *s, const exo_params *p, float theta_ref_ext, float theta_p,
                           float tau_act, float tau_pay_hat, exo_outputs *out)
{
    float M_a = p->M_a, B_a = p->B_a, G_a = p->G_a;
    float tau_adm, theta_ref;
    if (!s->started) {
        /* the reference starts at the measured arm angle, with zero speed */
        admittance_init(&s->adm, p->admittance_method, theta_p, 0.0f);
    }
    tau_adm = tau_act;
    switch (p->high_level) {
    case EXO_HIGH_EXTERNAL:
        theta_ref = theta_ref_ext;
        s->adm.theta = theta_ref;
        s->adm.omega = 0.0f;
        break;
    case EXO_HIGH_ADAPTIVE:
        admittance_adapt_params(1.0f - p->advantage, p->J_p, tau_pay_hat, p->M_a_min, p->M_a_max,
                                p->G_a_min, p->G_a_max, &M_a, &G_a);
        theta_ref = admittance_step(&s->adm, M_a, B_a, G_a, tau_adm, p->ts);
        break;
    case EXO_HIGH_MODIFIED:
        tau_adm = admittance_modify_interaction(tau_act, p->tau_pay_hand, p->advantage, G_a, theta_p);
        theta_ref = admittance_step(&s->adm, M_a, B_a, G_a, tau_adm, p->ts);
        break;
    case EXO_HIGH_CONSTANT:
    default:
        theta_ref = admittance_step(&s->adm, M_a, B_a, G_a, tau_adm, p->ts);
        break;
    }
    out->tau_adm = tau_adm;
    out->M_a = M_a; out->B_a = B_a; out->G_a = G_a;
    return theta_ref;
}

/* ---- 8. low level (chapter 4) ---- */

/* LQRI (Eq. 4.13): the fixed gains K (K5 the integral gain) and their feed-forward F;
 * returns the current command. */
static float exo_control_lqri(exo_state *s, const exo_params *p, float beta, const float x[4],
                              float theta_ref, float K[5], float *F)
{
    int32_t i;
    for (i = 0; i < 5; ++i) {
        K[i] = p->lqri_K[i];
    }
    *F = lqri_compute_feedforward(K, p->lqri_G_p, p->lqri_k_L, p->n_gear, beta, p->k_t);
    return lqri_step(&s->lqri, K, *F, x, theta_ref, p->ts);
}

/* Feed-forward F of the gain schedule at the clamped scheduling point (xs, ys). */
static float exo_schedule_feedforward(const exo_params *p, const gainsched_set *set, float beta,
                                      const float K[GAINSCHED_N_GAINS], float xs, float ys,
                                      float theta_d, float tau_vsm)
{
    const float k_out = (set->output_kind == GAINSCHED_OUTPUT_MOTOR_TORQUE) ? 1.0f : p->k_t;
    /* deflection term of F: tangent K_tot (Appendix C) or the secant tau_vsm/theta_d
       of the same model (-> c1 at theta_d = 0), clamped like the schedule */
    float k_ff = ys;
    if (p->ff_stiffness == EXO_FF_SECANT) {
        const float sec = (fabsf(theta_d) > 1.0e-6f) ? tau_vsm / theta_d : p->vsm_c1;
        k_ff = ctl_clamp_float(sec, set->y_min, set->y_max);
    }
    return (set->feedforward == GAINSCHED_FF_APPENDIX_C)
               ? gainsched_compute_feedforward(K, xs, k_ff, p->n_gear, beta, k_out)
               : 0.0f;
}

/* Gain schedule lookup: the gain polynomials due at this sample (all of them until the
 * schedule has been evaluated once, then gain i where i mod gain_update_every is the phase)
 * into s->K_held, and F into s->F_held with K4; the others are held. */
static void exo_schedule_gains(exo_state *s, const exo_params *p, const gainsched_set *set,
                               float beta, float tau_pay_hat, float k_sched, float theta_d,
                               float tau_vsm, uint32_t *status)
{
    /* the gains and the feed-forward use the same (clamped) scheduling point */
    const float xs = ctl_clamp_float(tau_pay_hat, set->x_min, set->x_max);
    const float ys = ctl_clamp_float(k_sched, set->y_min, set->y_max);
    const int32_t every = p->gain_update_every;
    const int32_t all = !s->gains_valid;
    int32_t i;
    if (s->gain_phase >= every) {
        s->gain_phase = 0; /* gain_update_every was lowered between samples */
    }
    if (xs != tau_pay_hat || ys != k_sched) {
        *status |= SAFETY_STATUS_SCHEDULE_CLAMPED;
    }
    for (i = 0; i < GAINSCHED_N_GAINS; ++i) {
        if (all || i % every == s->gain_phase) {
            s->K_held[i] = gainsched_eval_poly(&set->gain[i], xs, ys);
        }
    }
    if (all || (GAINSCHED_N_GAINS - 1) % every == s->gain_phase) {
        s->F_held = exo_schedule_feedforward(p, set, beta, s->K_held, xs, ys, theta_d, tau_vsm);
    }
    s->gains_valid = 1;
    s->gain_phase = (s->gain_phase + 1 < every) ? s->gain_phase + 1 : 0;
}

/* GS-LQR: the held scheduled gains K1..K4 and F (K5 stays 0), the control law, and the motor
 * torque of a torque-output gain set turned into current; returns the current command. */
static float exo_control_gslqr(exo_state *s, const exo_params *p, const gainsched_set *set,
                               float beta, const float x[4], float theta_ref, const exo_outputs *out,
                               float K[5], float *F, uint32_t *status)
{
    float u;
    int32_t i;
    exo_schedule_gains(s, p, set, beta, out->tau_pay_hat, out->k_sched, out->theta_d, out->tau_vsm,
                       status);
    for (i = 0; i < GAINSCHED_N_GAINS; ++i) {
        K[i] = s->K_held[i];
    }
    *F = s->F_held;
    u = gainsched_compute_control(K, x, *F, theta_ref);
    if (set->output_kind == GAINSCHED_OUTPUT_MOTOR_TORQUE) {
        u = u / p->k_t;
    }
    return u;
}

/* The low level chosen (GS-LQR without a gain set: SAFETY_FAULT_PARAMS, u = 0); returns the
 * current command u, the gains and feed-forward used go into out->K and out->F. */
static float exo_low_level(exo_state *s, const exo_params *p, const gainsched_set *set, float beta,
                           const float x[4], float theta_ref, uint32_t *faults, uint32_t *status,
                           exo_outputs *out)
{
    float K[5] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    float F = 0.0f;
    float u = 0.0f;
    int32_t i;
    if (p->low_level == EXO_LOW_LQRI) {
        u = exo_control_lqri(s, p, beta, x, theta_ref, K, &F);
    } else if (set == (const gainsched_set *)0) {
        *faults |= SAFETY_FAULT_PARAMS;
    } else {
        u = exo_control_gslqr(s, p, set, beta, x, theta_ref, out, K, &F, status);
    }
    for (i = 0; i < 5; ++i) {
        out->K[i] = K[i];
    }
    out->F = F;
    return u;
}

/* ---- 9. guards and output stage (Eq. 6.2) ---- */

/* Every internal signal the command depends on must be finite; returns the fault if not. */
static uint32_t exo_check_internal(const exo_state *s, const float x[4], float theta_ref, float u,
                                   const exo_outputs *out)
{
    const float internal[8] = {u, theta_ref, s->adm.omega, out->tau_pay_hat, out->k_sched, out->F,
                               x[0], x[2]};
    return safety_check_finite(internal, 8, SAFETY_FAULT_COMPUTE_NONFINITE);
}

/* The command, the reference, the state used by the feedback, the interaction torque and the
 * latched faults into out. */
static void exo_report(const exo_state *s, const float x[4], float tau_act, float theta_ref, float u,
                       exo_outputs *out)
{
    out->u = u;
    out->theta_ref = theta_ref;
    out->omega_ref = s->adm.omega;
    out->theta_p = x[1]; out->omega_p = x[0]; out->theta_m = x[3]; out->omega_m = x[2];
    out->tau_act = tau_act;
    out->faults = s->faults;
}

/* Current command -> duty, direction, enable (the safe output while a fault is latched);
 * out->status gets this sample's status bits. */
static void exo_drive_output(exo_state *s, const exo_params *p, float u, uint32_t status,
                             exo_outputs *out)
{
    output_params op;
    output_command oc;
    if (s->faults) {
        exo_fill_safe(p, out);
        s->i_prev = 0.0f;
        out->status = status | SAFETY_STATUS_DISABLED;
        return;
    }
    op.I_max = p->I_max;
    op.duty_offset = p->duty_offset;
    op.full_scale = p->pwm_full_scale;
    op.duty_clamp = p->duty_clamp;
    output_map_current(&op, u, 1, &oc);
    out->duty = oc.duty;
    out->duty_counts = oc.duty_counts;
    out->dir = oc.dir;
    out->enable = oc.enable;
    out->i_cmd = oc.i_cmd;
    if (oc.saturated) {
        status |= SAFETY_STATUS_SATURATED;
    }
    s->i_prev = oc.i_cmd;
    out->status = status;
}

void exo_controller_step(exo_state *s, const exo_params *p, const exo_inputs *in, exo_outputs *out)
{
    const float beta = p->eta_g / (p->n_gear * p->n_gear);
    const gainsched_set *const set = gainsets_find(p->gainset_id); /* schedule and its domain */
    uint32_t faults;
    uint32_t status = 0u;
    float theta_p_raw, theta_m, tau_meas; /* engineering units, unfiltered */
    float theta_p, omega_p, omega_m;      /* filtered arm angle, speeds */
    float x[4];                           /* feedback state: omega_p, theta_p, omega_m, theta_m */
    float tau_act, theta_ref, u;

    if (!s->initialised) {
        exo_controller_init(s, p);
    }
    out->faults = s->faults;
    out->status = 0u;
    if (s->faults & SAFETY_FAULT_PARAMS) {
        exo_fill_safe(p, out);
        out->status = SAFETY_STATUS_DISABLED;
        return;
    }

    faults = exo_convert_inputs(p, in, &theta_p_raw, &theta_m, &tau_meas);
    if (faults & SAFETY_FAULT_INPUT_NONFINITE) {
        /* never feed NaN into the filter states */
        s->faults |= faults;
        out->faults = s->faults;
        exo_fill_safe(p, out);
        out->status = SAFETY_STATUS_DISABLED;
        return;
    }
    exo_filter_sensors(s, p, theta_p_raw, theta_m, &theta_p, &omega_p, &omega_m);
    x[0] = omega_p; x[1] = theta_p; x[2] = omega_m; x[3] = theta_m;
    exo_vsm_model(p, theta_m, theta_p, out);
    faults |= exo_check_plausibility(p, theta_p_raw, out->theta_d, tau_meas, omega_p, omega_m);
    tau_act = exo_interaction_torque(p, tau_meas, theta_p, out->tau_vsm);
    faults |= exo_estimate(s, p, set, beta, theta_p_raw, theta_m, theta_p, tau_act, x, &status, out);
    theta_ref = exo_reference(s, p, in->theta_ref_ext, theta_p, tau_act, out->tau_pay_hat, out);
    u = exo_low_level(s, p, set, beta, x, theta_ref, &faults, &status, out);
    faults |= exo_check_internal(s, x, theta_ref, u, out);
    s->faults |= faults;
    s->started = 1;
    exo_report(s, x, tau_act, theta_ref, u, out);
    exo_drive_output(s, p, u, status, out);
}
