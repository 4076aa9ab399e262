/* admittance.c - see admittance.h (thesis Eqs. 5.1, 5.7-5.12). */
#include "admittance.h"

#include <math.h>

#include "ctl_common.h"
#include "fastmath.h"

void admittance_init(admittance_state *s, int32_t method, float theta0, float tau0)
{
    s->theta = theta0;
    s->omega = 0.0f;
    s->tau_prev = tau0;
    s->method = method;
}

float admittance_step(admittance_state *s, float M_a, float B_a, float G_a, float tau, float ts)
{
    if (s->method == ADMITTANCE_EULER) {
        const float acc = (tau - B_a * s->omega - G_a * s->theta) / M_a;
        s->omega = s->omega + acc * ts;
        s->theta = s->theta + s->omega * ts;
    } else {
        /* (I - h A) x_k = (I + h A) x_{k-1} + h b (tau_k + tau_{k-1}), h = Ts/2,
         * A = [0 1; -G/M -B/M], b = [0; 1/M]; rows scaled by M so that M = 0 is allowed. */
        const float h = 0.5f * ts;
        const float r0 = s->theta + h * s->omega;
        const float m_r1 = -h * G_a * s->theta + (M_a - h * B_a) * s->omega + h * (tau + s->tau_prev);
        const float den = M_a + h * B_a + h * h * G_a;
        const float theta = ((M_a + h * B_a) * r0 + h * m_r1) / den;
        const float omega = (-h * G_a * r0 + m_r1) / den;
        s->theta = theta;
        s->omega = omega;
    }
    s->tau_prev = tau;
    return s->theta;
}

void admittance_adapt_params(float felt, float J_hat, float tau_pay_hat, float M_min, float M_max,
                             float G_min, float G_max, float *M_a, float *G_a)
{
    *M_a = ctl_clamp_float(felt * J_hat, M_min, M_max);
    *G_a = ctl_clamp_float(felt * tau_pay_hat, G_min, G_max);
}

float admittance_modify_interaction(float tau_act, float tau_pay_hand, float k_0, float G_a,
                                    float theta_p)
{
    return tau_act + (k_0 * tau_pay_hand + G_a) * ctl_sinf(theta_p);
}

float admittance_estimate_interaction(float tau_vsm, float theta_p, float tau_arm)
{
    return tau_arm * ctl_sinf(theta_p) - tau_vsm;
}
