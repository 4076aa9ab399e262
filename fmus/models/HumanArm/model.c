/*
 * HumanArm - elbow dynamics of the user (thesis section 3.3) and the cuff to the exoskeleton.
 *
 * arm_model 1, 2-DoF Euler-Lagrange (Eqs. 3.15-3.33), second row of Eq. 3.27 with the
 * shoulder motion theta_1(t) given (inputs theta_1, omega_1, alpha_1):
 *   X22' domega_2 = tau_h + tau_muscle - tau_act - X12' alpha_1 - B2' - G2'
 *   X_ij, B_i, G_i from Eqs. 3.29-3.33 with Table 3.5 (body mass and height);
 *   primes add the hand load m_L as a point mass at the wrist (distance FA from the elbow):
 *   X22' = X22 + m_L FA^2, X12' = X12 + m_L (FA^2 + UA FA cos theta_2),
 *   B2' = B2 + m_L UA FA omega_1^2 sin theta_2, G2' = G2 + m_L g FA sin(theta_1 + theta_2);
 *   tau_muscle = -k_muscle (theta_2 - theta_rest) - b_muscle omega_2 (assumption: the
 *   thesis' arm model has no muscle, section 3.3 notes it would add stiffness and damping).
 * arm_model 2, simplified impedance (Eq. 3.34, hand load as Eq. 5.15):
 *   m_h domega_2 = tau_h - tau_act - b_h omega_2 - k_h (theta_2 - theta_rest)
 *                  - (m_L g FA) theta_2
 * Cuff (assumption): tau_act = k_cuff (theta_2 - theta_p) + b_cuff (omega_2 - omega_p) is
 * the torque the human applies on the exoskeleton link; its reaction -tau_act acts on the
 * elbow.  The cuff compares theta_2 with theta_p, i.e. the exoskeleton base is taken as
 * aligned with the upper arm (theta_1 = 0 in the thesis' setup).
 * Inertia z axis: Eq. 3.15 puts the frontal radius of gyration in the z entry of I_1, I_2.
 */
#include "model_vars.h"

#include <math.h>
#include <stdio.h>

typedef struct {
    double fa_m, ua_m, fa, ua, dfa, dua, j1z, j2z;
} ArmGeometry;

static ArmGeometry arm_geometry(const ModelData *m)
{
    ArmGeometry a;
    const double rf = m->r[R_fa_rog_ratio], ru = m->r[R_ua_rog_ratio];
    a.fa_m = m->r[R_fa_mass_ratio] * m->r[R_body_mass];        /* Table 3.5 */
    a.ua_m = m->r[R_ua_mass_ratio] * m->r[R_body_mass];
    a.fa = m->r[R_fa_length_ratio] * m->r[R_body_height];
    a.ua = m->r[R_ua_length_ratio] * m->r[R_body_height];
    a.dfa = m->r[R_fa_com_ratio] * a.fa;                        /* Eqs. 3.19/3.20 */
    a.dua = m->r[R_ua_com_ratio] * a.ua;
    a.j1z = a.ua_m * (ru * a.ua) * (ru * a.ua);                 /* Eq. 3.15 */
    a.j2z = a.fa_m * (rf * a.fa) * (rf * a.fa);
    return a;
}

void model_initialize(ModelData *m)
{
    const ArmGeometry a = arm_geometry(m);
    m->r[R_FA_m] = a.fa_m;
    m->r[R_UA_m] = a.ua_m;
    m->r[R_FA] = a.fa;
    m->r[R_UA] = a.ua;
    m->r[R_dFA] = a.dfa;
    m->r[R_dUA] = a.dua;
    m->r[R_j1z] = a.j1z;
    m->r[R_j2z] = a.j2z;
}

int model_validate(const ModelData *m, char *msg, size_t len)
{
    static const struct { int idx; const char *name; } pos[] = {
        { R_body_mass, "body_mass" }, { R_body_height, "body_height" },
        { R_fa_mass_ratio, "fa_mass_ratio" }, { R_ua_mass_ratio, "ua_mass_ratio" },
        { R_fa_length_ratio, "fa_length_ratio" }, { R_ua_length_ratio, "ua_length_ratio" },
        { R_fa_rog_ratio, "fa_rog_ratio" }, { R_ua_rog_ratio, "ua_rog_ratio" },
        { R_m_h, "m_h" },
    };
    size_t k;
    for (k = 0; k < sizeof pos / sizeof pos[0]; ++k) {
        const double v = m->r[pos[k].idx];
        if (!(v > 0.0) || !isfinite(v)) {
            snprintf(msg, len, "%s must be > 0 (Table 3.5 / Eq. 3.34), got %g", pos[k].name, v);
            return 1;
        }
    }
    if (!(m->r[R_k_cuff] >= 0.0) || !(m->r[R_b_cuff] >= 0.0)) {
        snprintf(msg, len, "k_cuff and b_cuff must be >= 0");
        return 1;
    }
    return 0;
}

void model_evaluate(ModelData *m)
{
    const ArmGeometry a = arm_geometry(m);
    const double th1 = m->r[R_theta_1], w1 = m->r[R_omega_1], al1 = m->r[R_alpha_1];
    const double th2 = m->r[R_theta_2], w2 = m->r[R_omega_2];
    const double g = m->r[R_g], ml = m->r[R_m_hand_load];
    const double c2 = cos(th2), s2 = sin(th2), s1 = sin(th1), s12 = sin(th1 + th2);
    const double tau_act = m->r[R_k_cuff] * (th2 - m->r[R_theta_p])
                           + m->r[R_b_cuff] * (w2 - m->r[R_omega_p]);

    /* Eqs. 3.29-3.33 (arm without hand load) */
    const double x11 = a.j1z + a.j2z + a.fa_m * a.dfa * a.dfa + a.fa_m * a.ua * a.ua
                       + a.ua_m * a.dua * a.dua + 2.0 * a.dfa * a.fa_m * a.ua * c2;
    const double x12 = a.j2z + a.fa_m * a.dfa * a.dfa + a.dfa * a.fa_m * a.ua * c2;
    const double x22 = a.j2z + a.fa_m * a.dfa * a.dfa;
    const double b1 = -a.fa_m * a.ua * w2 * a.dfa * (2.0 * w1 + w2) * s2;
    const double b2 = a.fa_m * a.ua * w1 * w1 * a.dfa * s2;
    const double g1 = a.fa_m * g * (a.dfa * s12 + a.ua * s1) + a.ua_m * g * a.dua * s1;
    const double g2 = a.fa_m * g * a.dfa * s12;

    double acc, tau_grav, tau_muscle;
    if (m->i[I_arm_model] == 2) {
        const double tau_pay_hand = ml * g * a.fa;                       /* Eq. 5.15 */
        tau_muscle = -m->r[R_k_h] * (th2 - m->r[R_theta_rest]) - m->r[R_b_h] * w2;
        tau_grav = tau_pay_hand * th2;
        acc = (m->r[R_tau_h] - tau_act + tau_muscle - tau_grav) / m->r[R_m_h];  /* Eq. 3.34 */
    } else {
        const double x22l = x22 + ml * a.fa * a.fa;
        const double x12l = x12 + ml * (a.fa * a.fa + a.ua * a.fa * c2);
        const double b2l = b2 + ml * a.ua * a.fa * w1 * w1 * s2;
        tau_grav = g2 + ml * g * a.fa * s12;
        tau_muscle = -m->r[R_k_muscle] * (th2 - m->r[R_theta_rest]) - m->r[R_b_muscle] * w2;
        acc = (m->r[R_tau_h] + tau_muscle - tau_act - x12l * al1 - b2l - tau_grav) / x22l;
    }

    m->r[R_X11] = x11;
    m->r[R_X12] = x12;
    m->r[R_X22] = x22;
    m->r[R_B1] = b1;
    m->r[R_B2] = b2;
    m->r[R_G1] = g1;
    m->r[R_G2] = g2;
    m->r[R_tau_act] = tau_act;
    m->r[R_tau_grav_elbow] = tau_grav;
    m->r[R_tau_muscle] = tau_muscle;
    m->r[R_der_theta_2] = w2;
    m->r[R_der_omega_2] = acc;
}

bool model_event_update(ModelData *m)
{
    model_evaluate(m);
    return false;
}
