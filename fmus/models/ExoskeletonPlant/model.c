/*
 * ExoskeletonPlant - the assistive arm exoskeleton with its VSM (thesis chapter 3, 6).
 *
 * States theta_m, omega_m (motor), theta_p, omega_p (link).
 *   theta_d = theta_m / n - theta_p                                        (Eq. 4.15)
 *   tau_vsm, k_vsm = vsm_eval(theta_d)         (fmus/physics/vsm.c, Eqs. 3.8-3.11)
 *   J_tot domega_m = tau_m - (B_m + beta B_vsm) omega_m - T_cg s_m - tau_reflected
 *                                                                (Eqs. 3.12, 3.13)
 *   J_link domega_p = tau_vsm + tau_act - (B_vsm + B_p) omega_p - T_cp s_p - tau_pay
 *                                                                         (Eq. 3.14)
 *   tau_pay = (M l_M + m_p l_p) g sin(theta_p)
 *
 * Coulomb friction sign(omega) is regularised as tanh(omega / omega_eps): the plant is
 * co-simulated with sampled controllers and linearised for the gain design, both of which
 * need a right-hand side that is continuous and differentiable in the states.
 *
 * Efficiency: beta = 1/(eta n^2) with eta = eta_wg (default; see efficiency() below).
 *
 * Worm-gear self-locking (sections 3.2.3, 6.1): Eq. 3.12 reflects n beta tau_vsm onto the
 * motor.  That holds while the motor drives the load (power motor -> link, omega_m and
 * tau_vsm of equal sign).  When the link would back-drive the motor the worm gear passes
 * only the fraction eta_back (0 = self-locking: "the torque transferred from the VSM to
 * the motor is pure friction").  The two are blended by the smooth sign of the power
 *   w = 0.5 (1 + tanh(omega_m / omega_eps_lock) tanh(tau_vsm / tau_eps_lock)),
 *   tau_reflected = (w + (1 - w) eta_back) n beta tau_vsm.
 * (A product of two tanh instead of tanh(power / P_eps) keeps d tau / d omega_m bounded by
 * n beta |tau_vsm| / (2 omega_eps_lock), so the stiffness of the ODE does not grow with
 * tau_vsm^2.)
 *
 * Motor current: input_mode 1 = ESCON current mode, i = clamp(i_cmd, +-I_max);
 * input_mode 2 = PWM (Eq. 6.2 inverted): duty quantised to P_res levels, below
 * duty_threshold (1.59 %) not registered (i = 0), otherwise |i| = (duty - duty_zero)
 * I_max clamped to [0, I_max] (10 % = 0 A), sign from dir.  enable = false: i = 0.
 * The current loop is ideal (assumption: ESCON current bandwidth >> mechanics).
 *
 * Raw sensors (section 6.3), inverted calibrations theta = gain raw + offset; integer-valued
 * counts held in Real continuous outputs (they change between events):
 *   arm encoder ADC   round((theta_p - off)/gain), clamped to 0..adc_max   (Eq. 6.3)
 *   motor encoder     floor((theta_m - off)/gain) (counter semantics)      (Eq. 6.5)
 *   load cell (HX711) round((tau_act - off)/gain), clamped to 24-bit        (Eq. 6.6)
 */
#include "model_vars.h"
#include "vsm.h"
#include "vsm_model_params.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#define PLANT_TWO_PI 6.283185307179586476925286766559

/* Efficiency eta of Eq. 3.12's beta (fmus/models/README.md, "Efficiency"):
 * efficiency_source 1 = eta_wg (Table 3.4; the stage whose reflected inertia Eq. 3.13
 * divides by to give Table 3.4's J_tot; default), 2 = eta_wg eta_mg (Table 3.4, both
 * stages), 3 = eta_g (Appendix C's feed-forward constant). */
static double efficiency(const ModelData *m)
{
    switch (m->i[I_efficiency_source]) {
    case 2: return m->r[R_eta_wg] * m->r[R_eta_mg];
    case 3: return m->r[R_eta_g];
    default: return m->r[R_eta_wg];
    }
}

/* beta of Eqs. 3.12/3.13.  efficiency_convention 1 (default): beta = 1/(eta n^2), the
 * driven gear divides by its efficiency, which is the convention that reproduces Table
 * 3.4's J_tot from Eq. 3.13; 2: beta = eta/n^2 (Appendix C's beta = eta_g/n^2 line, the
 * controller's internal number; the pre-issue-12 plant default with efficiency_source 3). */
static double beta_of(const ModelData *m)
{
    const double n2 = m->r[R_n_gear] * m->r[R_n_gear];
    const double eta = efficiency(m);
    return (m->i[I_efficiency_convention] == 2) ? eta / n2 : 1.0 / (eta * n2);
}

static double link_inertia(const ModelData *m)
{
    return m->r[R_J_p] + (m->b[B_payload_adds_inertia]
                              ? m->r[R_M_payload] * m->r[R_l_M] * m->r[R_l_M] : 0.0);
}

static double payload_torque(const ModelData *m, double theta_p)
{
    return (m->r[R_M_payload] * m->r[R_l_M] + m->r[R_m_p] * m->r[R_l_p]) * m->r[R_g]
           * sin(theta_p);
}

static double clampd(double x, double lo, double hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

/* An integer-valued count (x already rounded) clamped to [lo, hi]; NaN gives 0. The counts
 * are Real continuous outputs: they change between events, which FMI forbids for discrete
 * (Integer) variables. */
static double to_count(double x, double lo, double hi)
{
    if (!(x == x)) return 0.0;   /* NaN guard */
    return clampd(x, lo, hi);
}

static double motor_current(ModelData *m)
{
    double i = 0.0;
    const double i_max = m->r[R_I_max];
    if (m->i[I_input_mode] == 2) {
        const double levels = (double)(m->i[I_pwm_resolution] - 1);
        const double counts = floor(clampd(m->r[R_duty], 0.0, 1.0) * levels + 0.5);
        const double dq = counts / levels;
        m->r[R_duty_quantised] = dq;
        if (m->b[B_enable] && dq >= m->r[R_duty_threshold]) {
            const double mag = clampd((dq - m->r[R_duty_zero]) * i_max, 0.0, i_max);
            i = m->b[B_dir] ? mag : -mag;
        }
    } else {
        m->r[R_duty_quantised] = 0.0;
        if (m->b[B_enable]) i = clampd(m->r[R_i_cmd], -i_max, i_max);
    }
    return i;
}

/* Static deflection where tau_vsm(theta_d) = target (bisection; tau_vsm is increasing on
   the bracket for all three variants with their default parameters). */
static double static_deflection(const VsmParams *p, double target)
{
    double lo = -1.0, hi = 1.0;
    int it;
    if (p->type == VSM_TYPE_MAGNETIC) {
        hi = 0.999 * PLANT_TWO_PI / (double)p->mag.n_poles;   /* stay inside pole pair 0 */
        lo = -hi;
    }
    for (it = 0; it < 80; ++it) {
        const double mid = 0.5 * (lo + hi);
        if (vsm_eval(p, mid, 0).tau < target) lo = mid; else hi = mid;
    }
    return 0.5 * (lo + hi);
}

void model_initialize(ModelData *m)
{
    const VsmParams p = vsm_params_from_model(m);
    const double n = m->r[R_n_gear];
    m->r[R_beta] = beta_of(m);
    m->r[R_J_link] = link_inertia(m);
    m->r[R_motor_enc_counts_per_rev] = PLANT_TWO_PI / fabs(m->r[R_motor_enc_gain]);

    if (m->i[I_init_mode] == 1 || m->i[I_init_mode] == 2) {
        double theta_d0 = m->r[R_theta_d0];
        if (m->i[I_init_mode] == 2) {
            theta_d0 = static_deflection(&p, payload_torque(m, m->r[R_theta_p])
                                                 - m->r[R_tau_act]);
        }
        m->r[R_theta_m] = n * (m->r[R_theta_p] + theta_d0);
        m->r[R_omega_m] = n * m->r[R_omega_p];
    }
    m->i[I_slip_count] = 0;
    m->i[I_pole_index] = 0;
    if (p.type == VSM_TYPE_MAGNETIC) {
        m->i[I_pole_index] = (int32_t)vsm_mag_pole_index(&p.mag, m->r[R_theta_m] / n
                                                                      - m->r[R_theta_p]);
    }
}

static int positive(const ModelData *m, int idx, const char *name, const char *why,
                    char *msg, size_t len)
{
    if (m->r[idx] > 0.0 && isfinite(m->r[idx])) return 0;
    snprintf(msg, len, "%s must be > 0 (%s), got %g", name, why, m->r[idx]);
    return 1;
}

static int nonzero(const ModelData *m, int idx, const char *name, char *msg, size_t len)
{
    if (m->r[idx] != 0.0 && isfinite(m->r[idx])) return 0;
    snprintf(msg, len, "%s must be finite and non-zero (calibration slope, section 6.3)", name);
    return 1;
}

int model_validate(const ModelData *m, char *msg, size_t len)
{
    const VsmParams p = vsm_params_from_model(m);
    if (positive(m, R_J_tot, "J_tot", "motor-side inertia, Eq. 3.13", msg, len)) return 1;
    if (positive(m, R_J_p, "J_p", "link inertia, Eq. 3.14", msg, len)) return 1;
    if (positive(m, R_n_gear, "n_gear", "gear ratio, Eq. 3.12", msg, len)) return 1;
    if (positive(m, R_k_t, "k_t", "torque constant, Eq. 6.1", msg, len)) return 1;
    if (positive(m, R_I_max, "I_max", "current limit, Eq. 6.2", msg, len)) return 1;
    if (positive(m, R_omega_eps_m, "omega_eps_m", "friction regularisation", msg, len)) return 1;
    if (positive(m, R_omega_eps_p, "omega_eps_p", "friction regularisation", msg, len)) return 1;
    if (positive(m, R_omega_eps_lock, "omega_eps_lock", "self-locking blend", msg, len)) return 1;
    if (positive(m, R_tau_eps_lock, "tau_eps_lock", "self-locking blend", msg, len)) return 1;
    if (m->i[I_efficiency_convention] != 2 && !(efficiency(m) > 0.0)) {
        snprintf(msg, len, "the gear efficiency selected by efficiency_source %d must be > 0 "
                 "when beta = 1/(eta n^2) (efficiency_convention 1), got %g",
                 (int)m->i[I_efficiency_source], efficiency(m));
        return 1;
    }
    if (!(m->r[R_g] >= 0.0)) {
        snprintf(msg, len, "g must be >= 0 (Table 3.4)");
        return 1;
    }
    if (!(m->r[R_duty_threshold] <= m->r[R_duty_zero])) {
        snprintf(msg, len, "duty_threshold must not exceed duty_zero (section 6.1.2)");
        return 1;
    }
    if (nonzero(m, R_arm_enc_gain, "arm_enc_gain", msg, len)) return 1;
    if (nonzero(m, R_motor_enc_gain, "motor_enc_gain", msg, len)) return 1;
    if (nonzero(m, R_loadcell_gain, "loadcell_gain", msg, len)) return 1;
    if (m->i[I_input_mode] == 2 && m->i[I_pwm_resolution] < 2) {
        snprintf(msg, len, "pwm_resolution must be >= 2 (Eq. 6.2)");
        return 1;
    }
    return vsm_validate(&p, msg, len);
}

void model_evaluate(ModelData *m)
{
    const VsmParams p = vsm_params_from_model(m);
    const double n = m->r[R_n_gear];
    const double beta = beta_of(m);
    const double j_link = link_inertia(m);   /* M_payload is tunable */
    const double theta_m = m->r[R_theta_m], omega_m = m->r[R_omega_m];
    const double theta_p = m->r[R_theta_p], omega_p = m->r[R_omega_p];
    const double theta_d = theta_m / n - theta_p;                       /* Eq. 4.15 */
    const int k = (int)m->i[I_pole_index];
    const VsmOut vsm = vsm_eval(&p, theta_d, k);
    const double i_motor = motor_current(m);
    const double tau_m = m->r[R_k_t] * i_motor;                         /* Eq. 6.1 */
    const double tau_pay = payload_torque(m, theta_p);
    const double w = 0.5 * (1.0 + tanh(omega_m / m->r[R_omega_eps_lock])
                                      * tanh(vsm.tau / m->r[R_tau_eps_lock]));
    const double tau_refl = (w + (1.0 - w) * m->r[R_eta_back]) * n * beta * vsm.tau;
    const double fric_m = m->r[R_T_cg] * tanh(omega_m / m->r[R_omega_eps_m]);
    const double fric_p = m->r[R_T_cp] * tanh(omega_p / m->r[R_omega_eps_p]);

    m->r[R_theta_d] = theta_d;
    m->r[R_tau_vsm] = vsm.tau;
    m->r[R_k_vsm] = vsm.k;
    m->r[R_i_motor] = i_motor;
    m->r[R_tau_m] = tau_m;
    m->r[R_tau_pay] = tau_pay;
    m->r[R_tau_reflected] = tau_refl;
    m->r[R_w_drive] = w;
    m->r[R_beta] = beta;
    m->r[R_J_link] = j_link;

    m->r[R_der_theta_m] = omega_m;
    m->r[R_der_omega_m] = (tau_m - (m->r[R_B_m] + beta * m->r[R_B_vsm]) * omega_m - fric_m
                           - tau_refl) / m->r[R_J_tot];                  /* Eq. 3.12 */
    m->r[R_der_theta_p] = omega_p;
    m->r[R_der_omega_p] = (vsm.tau + m->r[R_tau_act] - (m->r[R_B_vsm] + m->r[R_B_p]) * omega_p
                           - fric_p - tau_pay) / j_link;         /* Eq. 3.14 */

    m->r[R_z_slip] = (p.type == VSM_TYPE_MAGNETIC) ? vsm_mag_slip_indicator(&p.mag, theta_d, k)
                                                   : 1.0;

    /* raw sensor readings (section 6.3) */
    m->r[R_arm_encoder_raw] = to_count(
        floor((theta_p - m->r[R_arm_enc_offset]) / m->r[R_arm_enc_gain] + 0.5), 0.0,
        (double)m->i[I_adc_max]);
    m->r[R_motor_encoder_raw] = to_count(
        floor((theta_m - m->r[R_motor_enc_offset]) / m->r[R_motor_enc_gain]),
        -2147483648.0, 2147483647.0);
    m->r[R_loadcell_raw] = to_count(
        floor((m->r[R_tau_act] - m->r[R_loadcell_offset]) / m->r[R_loadcell_gain] + 0.5),
        -8388608.0, 8388607.0);
}

bool model_event_update(ModelData *m)
{
    const VsmParams p = vsm_params_from_model(m);
    if (p.type == VSM_TYPE_MAGNETIC) {
        const double theta_d = m->r[R_theta_m] / m->r[R_n_gear] - m->r[R_theta_p];
        const int k_old = (int)m->i[I_pole_index];
        const int k_new = vsm_mag_slip_update(&p.mag, theta_d, k_old);
        if (k_new != k_old) {
            m->i[I_slip_count] += (int32_t)abs(k_new - k_old);
            m->i[I_pole_index] = (int32_t)k_new;
        }
    }
    model_evaluate(m);
    return false;   /* states are continuous across a slip; only the torque jumps */
}
