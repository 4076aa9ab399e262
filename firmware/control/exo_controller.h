/* exo_controller.h - top-level controller of the thesis exoskeleton, called once per sample by the
 * DUE control interrupt and by the controller FMUs (docs/architecture.md, contracts 3 and 4).
 *
 *   exo_params p; exo_state s; exo_inputs in; exo_outputs out;
 *   exo_params_set_defaults(&p);                 (or exo_params_set_preset(&p, EXO_PRESET_...))
 *   if (exo_params_validate(&p) != EXO_PARAM_OK) -> exo_params_describe(code) names the problem
 *   exo_controller_init(&s, &p);
 *   every p.ts seconds: fill `in`, exo_controller_step(&s, &p, &in, &out), write out.duty/dir/enable
 *
 * The configuration is data in exo_params (low level, high level, estimator, interaction source,
 * gain set); the presets give the configurations of the thesis.  All structs are flat (float,
 * int32_t, uint32_t) so that other languages can mirror them.
 * Units SI; state order [omega_p, theta_p, omega_m, theta_m] (thesis Eq. 4.3); theta_p = 0 hanging
 * down; theta_d = theta_m/n - theta_p (Eq. 4.15); positive tau_vsm, tau_act and current drive theta_p
 * positive.  Fault and status codes: safety.h.
 */
#ifndef EXO_CONTROLLER_H
#define EXO_CONTROLLER_H

#include <stdint.h>

#include "admittance.h"
#include "ekf.h"
#include "lqri.h"
#include "payload.h"
#include "sensors.h"

enum { EXO_INPUT_RAW = 0, EXO_INPUT_ENGINEERING = 1 };
enum { EXO_LOW_GSLQR = 1, EXO_LOW_LQRI = 2 };
enum {
    EXO_HIGH_EXTERNAL = 0,      /* theta_ref from the input theta_ref_ext (position control, section 7.2) */
    EXO_HIGH_CONSTANT = 1,      /* constant admittance Eq. 5.1 */
    EXO_HIGH_ADAPTIVE = 2,      /* adaptive admittance Eqs. 5.7-5.9 (advantage 0 = low impedance) */
    EXO_HIGH_MODIFIED = 3       /* modified interaction torque, payload in the hand, Eqs. 5.11-5.12 */
};
enum {
    EXO_EST_INCREMENTAL = 1,    /* Appendix C incremental payload estimator (default, what ran) */
    EXO_EST_STATIC = 2,         /* Eq. 4.20 with the guard near theta_p = 0 */
    EXO_EST_EKF = 3             /* EKF states, payload and stiffness (ekf.h) */
};
enum { EXO_TAU_SENSOR = 0, EXO_TAU_SENSORLESS = 1 };
enum {
    EXO_FF_TANGENT = 0,         /* Appendix C: F's deflection term tau_pay / K_tot, the tangent
                                   stiffness at the measured deflection (default, what ran) */
    EXO_FF_SECANT = 1           /* tau_pay / (tau_vsm / theta_d), the secant: the deflection that
                                   holds a torque is torque / secant (analysis variant) */
};

enum {
    EXO_PRESET_GSLQR_CONSTANT = 1,   /* GS-LQR + constant admittance (section 7.3.1) */
    EXO_PRESET_GSLQR_ADAPTIVE = 2,   /* GS-LQR + adaptive admittance, advantage 0.5 (section 5.1.3) */
    EXO_PRESET_GSLQR_MODIFIED = 3,   /* GS-LQR + modified interaction, payload in hand (section 7.3.3) */
    EXO_PRESET_LOW_IMPEDANCE = 4,    /* GS-LQR + adaptive admittance with advantage 0 (section 7.3.2) */
    EXO_PRESET_LQRI = 5,             /* LQRI + constant admittance (section 4.2) */
    EXO_PRESET_SENSORLESS = 6,       /* GS-LQR + modified interaction, tau_act from tau_vsm (5.2, 7.4) */
    EXO_PRESET_EKF = 7,              /* GS-LQR + constant admittance, EKF estimates (4.3, 6.4) */
    EXO_PRESET_POSITION = 8          /* GS-LQR tracking theta_ref_ext (section 7.2) */
};

typedef struct {
    /* ---- configuration ---- */
    float ts;                 /* sample period [s] (thesis ran 5 ms; default 1 ms) */
    int32_t input_units;      /* EXO_INPUT_* */
    int32_t low_level;        /* EXO_LOW_* */
    int32_t high_level;       /* EXO_HIGH_* */
    int32_t estimator;        /* EXO_EST_* */
    int32_t tau_act_source;   /* EXO_TAU_* */
    int32_t gainset_id;       /* gainsets.h id (1 = thesis Appendix B) */
    int32_t admittance_method;/* ADMITTANCE_TUSTIN or ADMITTANCE_EULER */
    /* ---- sensors (section 6.3, Appendix C) ---- */
    float arm_gain, arm_offset;            /* theta_p = gain raw + offset */
    float motor_gain, motor_offset;        /* theta_m = gain raw + offset */
    float loadcell_gain, loadcell_offset;  /* tau_act = gain raw + offset */
    float arm_ewma_alpha;                  /* 0.1 */
    int32_t arm_avg_window;                /* 8 */
    int32_t motor_avg_window;              /* 2 */
    float arm_raw_min, arm_raw_max;        /* 0, 4095 (12-bit ADC) */
    float loadcell_raw_abs_max;            /* 8388607 (24-bit HX711) */
    /* ---- plant model used by the controller (Table 3.4, Appendix C) ---- */
    float n_gear;                          /* 270 */
    float eta_g;                           /* 0.65; beta = eta_g / n^2 (Appendix C) */
    float k_t;                             /* 0.0281 N m/A */
    float vsm_c3, vsm_c2, vsm_c1, vsm_c0;  /* Eq. 3.10 */
    float J_p;                             /* link inertia for the adaptive admittance and EKF */
    float B_link;                          /* B_vsm + B_p (EKF) */
    float J_tot;                           /* motor inertia (EKF) */
    float B_motor;                         /* B_m + beta B_vsm (EKF) */
    /* ---- payload estimation (section 4.3, Appendix C) ---- */
    float payload_gain;                    /* 0.05 per sample (Appendix C) */
    float payload_sin_min;                 /* Eq. 4.20 guard on |sin theta_p| (static: held;
                                              incremental: frozen, payload.h) */
    float tau_pay_init;                    /* initial estimate [N m] */
    /* ---- high level (chapter 5) ---- */
    float M_a, B_a, G_a;                   /* admittance Eq. 5.1 */
    float advantage;                       /* assisted fraction k_0 (Eqs. 5.11/5.12; adaptive: f = 1 - k_0) */
    float tau_pay_hand;                    /* payload in the hand [N m] (Eq. 5.11; hard-coded in 7.3.3) */
    float M_a_min, M_a_max, G_a_min, G_a_max; /* adaptive admittance limits */
    float tau_arm;                         /* own-arm gravity amplitude for the sensorless estimate */
    /* ---- LQRI (section 4.2) ---- */
    float lqri_K[5];
    float lqri_G_p;                        /* gravity term G_p for Eq. 4.13 [N m/rad] */
    float lqri_k_L;                        /* linear stiffness for Eq. 4.13 [N m/rad] */
    /* ---- EKF (ekf.h) ---- */
    float ekf_q[6], ekf_r[2], ekf_p0[6];
    float ekf_k0;                          /* initial stiffness estimate */
    float ekf_tau_pay_max, ekf_k_min, ekf_k_max;
    /* ---- output stage (Eq. 6.2, Appendix C) ---- */
    float I_max, duty_offset, pwm_full_scale, duty_clamp;
    /* ---- safety limits ---- */
    float theta_p_min, theta_p_max;        /* plausible link range [rad] */
    float theta_d_max;                     /* plausible |deflection| [rad] */
    float tau_act_max;                     /* plausible |interaction torque| [N m] */
    float omega_p_max, omega_m_max;        /* plausible speeds [rad/s] */
    /* ---- evaluation rate of the gain schedule (added; appended to keep the layout) ---- */
    int32_t gain_update_every;             /* N >= 1: GS-LQR gain i (K1..K4) is re-evaluated at the
                                              samples k with k mod N == i mod N, and F with K4;
                                              between, the last values are held.  1 (default):
                                              every sample.  N >= 4: one polynomial per sample,
                                              the full schedule refreshed every N samples. */
    int32_t ff_stiffness;                  /* EXO_FF_*: stiffness in the GS-LQR feed-forward F
                                              (Appendix C form, gainsched.h); appended */
} exo_params;

typedef struct {
    float arm_encoder_raw;    /* EXO_INPUT_RAW: arm ADC counts */
    float motor_encoder_raw;  /* EXO_INPUT_RAW: motor encoder counts */
    float loadcell_raw;       /* EXO_INPUT_RAW: HX711 counts */
    float theta_p;            /* EXO_INPUT_ENGINEERING: link angle [rad] */
    float theta_m;            /* EXO_INPUT_ENGINEERING: motor angle [rad] */
    float tau_act;            /* EXO_INPUT_ENGINEERING: interaction torque [N m] */
    float theta_ref_ext;      /* EXO_HIGH_EXTERNAL: position reference [rad] */
} exo_inputs;

typedef struct {
    /* HAL outputs */
    float duty;               /* 0..1 */
    int32_t duty_counts;
    int32_t dir;
    int32_t enable;
    float i_cmd;              /* saturated current command [A] */
    /* observable internals */
    float u;                  /* low-level output before saturation [A] */
    float theta_ref, omega_ref;
    float theta_p, omega_p, theta_m, omega_m; /* state used by the feedback */
    float theta_d, tau_vsm, k_vsm;            /* Eqs. 4.15, 3.10, 3.11 (model) */
    float tau_act;            /* interaction torque used (measured or sensorless) */
    float tau_adm;            /* admittance input (tau_act or tau_b of Eq. 5.11) */
    float tau_pay_hat, k_sched; /* scheduling variables */
    float K[5];               /* gains used (K5 = LQRI integral gain, 0 for GS-LQR) */
    float F;                  /* feed-forward gain */
    float M_a, B_a, G_a;      /* admittance parameters used */
    float ekf_x[6];           /* EKF estimate (0 unless EXO_EST_EKF) */
    uint32_t faults;          /* latched SAFETY_FAULT_* */
    uint32_t status;          /* SAFETY_STATUS_* of this sample */
} exo_outputs;

typedef struct {
    int32_t initialised;
    int32_t started;          /* first sample seen */
    uint32_t faults;
    sensors_ewma arm_ewma;
    sensors_avgdiff arm_diff;
    sensors_avgdiff motor_diff;
    payload_incremental pay_inc;
    float tau_pay_static;
    admittance_state adm;
    lqri_state lqri;
    ekf_state ekf;
    float i_prev;             /* current applied during the last period (EKF input) */
    /* held gain schedule (gain_update_every; appended to keep the layout) */
    float K_held[4];
    float F_held;
    int32_t gain_phase;       /* k mod gain_update_every */
    int32_t gains_valid;      /* 0 until the whole schedule has been evaluated once */
} exo_state;

/* Parameter validation codes (0 = OK). */
enum {
    EXO_PARAM_OK = 0,
    EXO_PARAM_TS, EXO_PARAM_MODE, EXO_PARAM_GAINSET, EXO_PARAM_CALIBRATION, EXO_PARAM_FILTER,
    EXO_PARAM_MODEL, EXO_PARAM_PAYLOAD, EXO_PARAM_ADMITTANCE, EXO_PARAM_ADVANTAGE, EXO_PARAM_LQRI,
    EXO_PARAM_EKF, EXO_PARAM_OUTPUT, EXO_PARAM_LIMITS, EXO_PARAM_NONFINITE,
    EXO_PARAM_SCHEDULE_RATE
};

void exo_params_set_defaults(exo_params *p);
/* Defaults, then the configuration of the preset; returns 0, or -1 for an unknown preset. */
int32_t exo_params_set_preset(exo_params *p, int32_t preset);
int32_t exo_params_validate(const exo_params *p);
const char *exo_params_describe(int32_t code);

void exo_controller_init(exo_state *s, const exo_params *p);
void exo_controller_step(exo_state *s, const exo_params *p, const exo_inputs *in, exo_outputs *out);

#endif /* EXO_CONTROLLER_H */
