/* gainsched.c - see gainsched.h (thesis section 4.3, Appendices B and C). */
#include "gainsched.h"

#include "ctl_common.h"

#define GAINSCHED_MAX_POWER 8

float gainsched_eval_poly(const gainsched_poly *p, float x, float y)
{
    float xp[GAINSCHED_MAX_POWER];
    float yp[GAINSCHED_MAX_POWER];
    float sum = 0.0f;
    int32_t i;

    xp[0] = 1.0f;
    yp[0] = 1.0f;
    for (i = 1; i < GAINSCHED_MAX_POWER; ++i) {
        xp[i] = xp[i - 1] * x;
        yp[i] = yp[i - 1] * y;
    }
    for (i = 0; i < p->n_terms && i < GAINSCHED_MAX_TERMS; ++i) {
        const int32_t a = p->px[i];
        const int32_t b = p->py[i];
        if (a < 0 || a >= GAINSCHED_MAX_POWER || b < 0 || b >= GAINSCHED_MAX_POWER) {
            continue; /* codegen rejects such sets; skip defensively */
        }
        sum += p->coeff[i] * xp[a] * yp[b];
    }
    return sum;
}

int32_t gainsched_eval_gains(const gainsched_set *set, float x, float y, float K[GAINSCHED_N_GAINS])
{
    const float xc = ctl_clamp_float(x, set->x_min, set->x_max);
    const float yc = ctl_clamp_float(y, set->y_min, set->y_max);
    int32_t i;
    for (i = 0; i < GAINSCHED_N_GAINS; ++i) {
        K[i] = gainsched_eval_poly(&set->gain[i], xc, yc);
    }
    return (xc != x || yc != y) ? 1 : 0;
}

float gainsched_compute_feedforward(const float K[GAINSCHED_N_GAINS], float tau_pay, float k_vsm,
                                    float n_gear, float beta, float k_out)
{
    return K[1] + K[3] * n_gear * (tau_pay / k_vsm + 1.0f) + n_gear * beta * tau_pay / k_out;
}

float gainsched_compute_control(const float K[GAINSCHED_N_GAINS], const float x[4], float F,
                                float theta_ref)
{
    return -(K[0] * x[0] + K[1] * x[1] + K[2] * x[2] + K[3] * x[3]) + F * theta_ref;
}
