/* lqri.c - see lqri.h (thesis Eqs. 4.4, 4.13, 4.14). */
#include "lqri.h"

void lqri_init(lqri_state *s)
{
    s->integral = 0.0f;
    s->e_prev = 0.0f;
    s->started = 0;
}

float lqri_compute_feedforward(const float K[5], float G_p, float k_L, float n_gear, float beta,
                               float k_t)
{
    return n_gear * beta * G_p / k_t + K[1] + K[3] * n_gear * (G_p / k_L + 1.0f);
}

float lqri_step(lqri_state *s, const float K[5], float F, const float x[4], float theta_ref,
                float ts)
{
    const float e = theta_ref - x[1];
    if (!s->started) {
        s->e_prev = e;
        s->started = 1;
    }
    s->integral += ts * (e + s->e_prev) * 0.5f;
    s->e_prev = e;
    return -(K[0] * x[0] + K[1] * x[1] + K[2] * x[2] + K[3] * x[3]) - K[4] * s->integral
           + F * theta_ref;
}
