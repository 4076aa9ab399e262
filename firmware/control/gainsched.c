/* gainsched.c - see gainsched.h (thesis section 4.3, Appendices B and C). */
#include "gainsched.h"

#include "ctl_common.h"

/* Horner form in two variables: K = sum_i x^i q_i(y), q_i(y) = sum_j c_ij y^j, i.e.
 *   K = (..(q_m x + q_{m-1}) x + ..) x + q_0,   q_i = (..(c_i,n y + c_i,n-1) y + ..) y + c_i0,
 * with the coefficients already in that layout (codegen/gains.py).  A full degree-5 polynomial
 * (21 terms, Appendix B) costs 20 multiplies and 20 adds instead of the 56 multiplies and 21 adds
 * of power tables and monomial products, and no branch depends on the data; an absent term inside
 * a row costs a multiply-add of 0. */
float gainsched_eval_poly(const gainsched_poly *p, float x, float y)
{
    float sum = 0.0f;
    int32_t i, j;
    const int32_t top_x = p->top_x < GAINSCHED_MAX_POWER ? p->top_x : GAINSCHED_MAX_POWER - 1;
    for (i = top_x; i >= 0; --i) {
        const int32_t top_y = p->top_y[i] < GAINSCHED_MAX_POWER ? p->top_y[i]
                                                                : GAINSCHED_MAX_POWER - 1;
        float q = 0.0f;
        if (top_y >= 0) {
            q = p->c[i][top_y];
            for (j = top_y - 1; j >= 0; --j) {
                q = q * y + p->c[i][j];
            }
        }
        sum = (i == top_x) ? q : sum * x + q;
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
