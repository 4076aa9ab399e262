/* vsamc_controller.c - see vsamc_controller.h. */
#include "vsamc_controller.h"

#include <math.h>

#include "ctl_common.h"
#include "safety.h"
#include "vsamc.h"

void vsamc_params_set_defaults(vsamc_params *p)
{
    p->ts = 0.001f;
    p->mode = VSAMC_MODE_ESP;
    p->traj_mode = VSAMC_TRAJ_EXTERNAL;
    p->stiffness_control = 1;
    /* fmus/physics/vsm_magnetic_shape.toml and MagneticVSAJoint manifest (assumptions there) */
    p->n_poles = 36.0f;
    p->tau_max_A = 116.4f;
    p->gap_A = 0.003f;
    p->delta_max = 0.0034633f;
    p->r_sigma = 6283.185307f;
    p->mag_a = -0.5f; p->mag_b = 0.0f; p->mag_c = 1.5f; p->mag_d = 0.0f;
    p->M = 0.25f;
    p->B = 0.3f;
    p->mgl = 2.0f * 9.81f * 0.3f;
    p->K_p = 1000.0f;         /* assumption: the paper uses 10000 with its (unpublished) inertias; with the
                                 assumed M, B the push-through torque limits it (README) */
    p->gamma_link = 1.0f;     /* gamma_1 */
    p->gamma_motor = 1.0f;    /* gamma_2 */
    p->K_P_imp = 200.0f;      /* assumption: virtual stiffness */
    p->K_D_imp = 20.0f;       /* assumption: virtual damping */
    p->D_eta = 30.0f;         /* assumption: motor damping */
    p->B_sigma = 1e-5f;
    p->T_sigma = 0.05f;       /* assumption */
    p->gamma_sigma = 1.0f;    /* VSA-MC simulation tests */
    p->traj_t0 = 0.05f;       /* VSA-MC: 5th-order polynomial in 1 s starting at 0.05 s */
    p->traj_T = 1.0f;
    p->traj_q0 = 0.0f;
    p->traj_q1 = CTL_PI / 18.0f;
    p->tau_m_max = 200.0f;    /* assumption (rated torque 100 N m, Table 1) */
    p->tau_sigma_max = 1.0f;  /* assumption */
}

const char *vsamc_params_describe(int32_t code)
{
    switch (code) {
    case VSAMC_PARAM_OK: return "parameters valid";
    case VSAMC_PARAM_TS: return "sample period ts must be in (0, 0.1] s";
    case VSAMC_PARAM_MODE: return "mode must be 1 (ESP) or 2 (ES-pi), traj_mode 0 or 1, stiffness_control 0 or 1";
    case VSAMC_PARAM_COUPLER: return "coupler needs n_poles > 0, tau_max_A > 0, gap_A > 0, delta_max >= 0, r_sigma > 0 and a rising torque shape (mag_c > 0)";
    case VSAMC_PARAM_JOINT: return "joint needs M > 0, B > 0";
    case VSAMC_PARAM_GAINS: return "gains need K_p > 0, gamma_link, gamma_motor > 0, K_P_imp, K_D_imp, D_eta >= 0";
    case VSAMC_PARAM_STIFFNESS: return "stiffness PD needs B_sigma > 0, T_sigma > 0, gamma_sigma > 0";
    case VSAMC_PARAM_TRAJ: return "quintic trajectory needs traj_T > 0";
    case VSAMC_PARAM_LIMITS: return "tau_m_max and tau_sigma_max must be > 0";
    case VSAMC_PARAM_NONFINITE: return "a parameter is NaN or infinite";
    default: return "unknown parameter error";
    }
}

int32_t vsamc_params_validate(const vsamc_params *p)
{
    const float v[] = {p->ts, p->n_poles, p->tau_max_A, p->gap_A, p->delta_max, p->r_sigma, p->mag_a,
                       p->mag_b, p->mag_c, p->mag_d, p->M, p->B, p->mgl, p->K_p, p->gamma_link,
                       p->gamma_motor, p->K_P_imp, p->K_D_imp, p->D_eta, p->B_sigma, p->T_sigma,
                       p->gamma_sigma, p->traj_t0, p->traj_T, p->traj_q0, p->traj_q1, p->tau_m_max,
                       p->tau_sigma_max};
    if (!ctl_check_all_finite(v, (int)(sizeof v / sizeof v[0]))) {
        return VSAMC_PARAM_NONFINITE;
    }
    if (!(p->ts > 0.0f && p->ts <= 0.1f)) {
        return VSAMC_PARAM_TS;
    }
    if ((p->mode != VSAMC_MODE_ESP && p->mode != VSAMC_MODE_ESPI)
        || (p->traj_mode != VSAMC_TRAJ_EXTERNAL && p->traj_mode != VSAMC_TRAJ_QUINTIC)
        || (p->stiffness_control != 0 && p->stiffness_control != 1)) {
        return VSAMC_PARAM_MODE;
    }
    if (!(p->n_poles > 0.0f) || !(p->tau_max_A > 0.0f) || !(p->gap_A > 0.0f) || p->delta_max < 0.0f
        || !(p->r_sigma > 0.0f) || !(p->mag_c > 0.0f)) {
        return VSAMC_PARAM_COUPLER;
    }
    if (!(p->M > 0.0f) || !(p->B > 0.0f)) {
        return VSAMC_PARAM_JOINT;
    }
    if (!(p->K_p > 0.0f) || !(p->gamma_link > 0.0f) || !(p->gamma_motor > 0.0f) || p->K_P_imp < 0.0f
        || p->K_D_imp < 0.0f || p->D_eta < 0.0f) {
        return VSAMC_PARAM_GAINS;
    }
    if (!(p->B_sigma > 0.0f) || !(p->T_sigma > 0.0f) || !(p->gamma_sigma > 0.0f)) {
        return VSAMC_PARAM_STIFFNESS;
    }
    if (!(p->traj_T > 0.0f)) {
        return VSAMC_PARAM_TRAJ;
    }
    if (!(p->tau_m_max > 0.0f) || !(p->tau_sigma_max > 0.0f)) {
        return VSAMC_PARAM_LIMITS;
    }
    return VSAMC_PARAM_OK;
}

void vsamc_controller_init(vsamc_ctl_state *s, const vsamc_params *p)
{
    s->initialised = 1;
    s->step_count = 0u;
    s->faults = (vsamc_params_validate(p) == VSAMC_PARAM_OK) ? 0u : SAFETY_FAULT_PARAMS;
}

static void vsamc_fill_safe(vsamc_outputs *out)
{
    out->tau_m = 0.0f;
    out->tau_sigma = 0.0f;
    out->enable = 0;
}

void vsamc_controller_step(vsamc_ctl_state *s, const vsamc_params *p, const vsamc_inputs *in,
                           vsamc_outputs *out)
{
    vsamc_coupler c;
    vsamc_signals sig;
    vsamc_elastic e1;
    uint32_t faults = 0u;
    uint32_t status = 0u;
    float tau_m = 0.0f, tau_sigma = 0.0f, sigma_d = 0.0f;

    if (!s->initialised) {
        vsamc_controller_init(s, p);
    }
    out->status = 0u;
    out->faults = s->faults;
    if (s->faults & SAFETY_FAULT_PARAMS) {
        vsamc_fill_safe(out);
        out->status = SAFETY_STATUS_DISABLED;
        return;
    }
    {
        const float v[10] = {in->q, in->dq, in->theta, in->dtheta, in->sigma, in->dsigma,
                             in->q_d, in->dq_d, in->ddq_d, in->S_d};
        const int32_t n = (p->traj_mode == VSAMC_TRAJ_EXTERNAL) ? 10 : 6;
        faults |= safety_check_finite(v, n, SAFETY_FAULT_INPUT_NONFINITE);
        if (p->stiffness_control) {
            faults |= safety_check_finite(&in->S_d, 1, SAFETY_FAULT_INPUT_NONFINITE);
        }
    }
    if (faults) {
        s->faults |= faults;
        out->faults = s->faults;
        vsamc_fill_safe(out);
        out->status = SAFETY_STATUS_DISABLED;
        return;
    }

    c.n_poles = p->n_poles; c.tau_max_A = p->tau_max_A; c.gap_A = p->gap_A;
    c.delta_max = p->delta_max; c.r_sigma = p->r_sigma;
    c.a = p->mag_a; c.b = p->mag_b; c.c = p->mag_c; c.d = p->mag_d;

    sig.q = in->q; sig.dq = in->dq; sig.theta = in->theta; sig.dtheta = in->dtheta;
    sig.sigma = in->sigma; sig.dsigma = in->dsigma;
    if (p->traj_mode == VSAMC_TRAJ_QUINTIC) {
        const float t = (float)s->step_count * p->ts;
        vsamc_eval_quintic(t, p->traj_t0, p->traj_T, p->traj_q0, p->traj_q1, &sig.q_d, &sig.dq_d,
                           &sig.ddq_d);
    } else {
        sig.q_d = in->q_d; sig.dq_d = in->dq_d; sig.ddq_d = in->ddq_d;
    }
    s->step_count += 1u;

    vsamc_eval_elastic(&c, sig.theta - sig.q, sig.sigma, &e1);
    if (!(fabsf(e1.phi_bar) < 1.0f) || !(e1.psi > 0.0f)) {
        faults |= SAFETY_FAULT_PUSH_THROUGH; /* beyond 100 %: the coupler slips (VSA-MC Fig. 9) */
    }
    out->phi = sig.theta - sig.q;
    out->stiffness = vsamc_eval_stiffness0(&c, sig.sigma);
    out->q_d = sig.q_d; out->dq_d = sig.dq_d; out->ddq_d = sig.ddq_d;
    out->phi2 = 0.0f; out->K_D = 0.0f; out->D = 0.0f;

    if (!faults) {
        if (p->mode == VSAMC_MODE_ESP) {
            vsamc_esp_params ep;
            vsamc_esp_result r;
            ep.M = p->M; ep.B = p->B; ep.mgl = p->mgl;
            ep.K_p = p->K_p; ep.gamma_link = p->gamma_link; ep.gamma_motor = p->gamma_motor;
            vsamc_compute_esp(&c, &ep, &sig, &r);
            tau_m = r.tau_m;
            out->eta = r.eta; out->deta = r.deta; out->phi2 = r.phi2; out->K_D = r.K_D; out->D = r.D;
            if (r.saturated) {
                status |= SAFETY_STATUS_SATURATED;
            }
        } else {
            vsamc_espi_params ip;
            vsamc_espi_result r;
            ip.M = p->M; ip.B = p->B; ip.mgl = p->mgl;
            ip.K_P = p->K_P_imp; ip.K_D = p->K_D_imp; ip.D_eta = p->D_eta;
            vsamc_compute_espi(&c, &ip, &sig, &r);
            tau_m = r.tau_m;
            out->eta = r.eta; out->deta = r.deta; out->K_D = p->K_D_imp; out->D = p->D_eta;
        }
        if (p->stiffness_control) {
            vsamc_stiffness_params sp;
            int32_t limited = 0;
            sp.B_sigma = p->B_sigma; sp.T = p->T_sigma; sp.gamma_sigma = p->gamma_sigma;
            tau_sigma = vsamc_compute_stiffness_pd(&c, &sp, in->S_d, sig.sigma, sig.dsigma, &sigma_d,
                                                   &limited);
            if (limited) {
                status |= SAFETY_STATUS_STIFFNESS_LIMIT;
            }
        }
        {
            const float v[4] = {tau_m, tau_sigma, out->eta, out->deta};
            faults |= safety_check_finite(v, 4, SAFETY_FAULT_COMPUTE_NONFINITE);
        }
        if (fabsf(tau_m) > p->tau_m_max || fabsf(tau_sigma) > p->tau_sigma_max) {
            status |= SAFETY_STATUS_SATURATED;
        }
        tau_m = ctl_clamp_float(tau_m, -p->tau_m_max, p->tau_m_max);
        tau_sigma = ctl_clamp_float(tau_sigma, -p->tau_sigma_max, p->tau_sigma_max);
    }
    out->sigma_d = sigma_d;
    s->faults |= faults;
    out->faults = s->faults;
    if (s->faults) {
        vsamc_fill_safe(out);
        out->status = status | SAFETY_STATUS_DISABLED;
        return;
    }
    out->tau_m = tau_m;
    out->tau_sigma = tau_sigma;
    out->enable = 1;
    out->status = status;
}
