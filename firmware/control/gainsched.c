/* gainsched.c - see gainsched.h (thesis section 4.3, Appendices B and C). */
#include "gainsched.h"

#include "ctl_common.h"

#define GAINSCHED_MAX_POWER 8

/* Horner form in two variables: K = sum_i x^i q_i(y), q_i(y) = sum_j c_ij y^j, i.e.
 *   K = (..(q_m x + q_{m-1}) x + ..) x + q_0,   q_i = (..(c_i,n y + c_i,n-1) y + ..) y + c_i0.
 * The terms are scattered into c[px][py] first (integer work only; a repeated monomial is
 * summed).  A full degree-5 polynomial (21 terms, Appendix B) costs 20 multiplies and 20 adds
 * instead of the 56 multiplies and 21 adds of power tables and monomial products; absent terms
 * cost a multiply but no add. */
float gainsched_eval_poly(const gainsched_poly *p, float x, float y)
{
    float c[GAINSCHED_MAX_POWER][GAINSCHED_MAX_POWER];
    uint32_t seen[GAINSCHED_MAX_POWER]; /* bit j of seen[i]: c[i][j] holds a coefficient */
    int32_t top_y[GAINSCHED_MAX_POWER]; /* highest py present for px = i, -1 if none */
    int32_t top_x = -1;
    float sum = 0.0f;
    int32_t i, j, started = 0;

    for (i = 0; i < GAINSCHED_MAX_POWER; ++i) {
        seen[i] = 0u;
        top_y[i] = -1;
    }
    for (i = 0; i < p->n_terms && i < GAINSCHED_MAX_TERMS; ++i) {
        const int32_t a = p->px[i];
        const int32_t b = p->py[i];
        if (a < 0 || a >= GAINSCHED_MAX_POWER || b < 0 || b >= GAINSCHED_MAX_POWER) {
            continue; /* codegen rejects such sets; skip defensively */
        }
        if (seen[a] & (1u << b)) {
            c[a][b] += p->coeff[i];
        } else {
            c[a][b] = p->coeff[i];
            seen[a] |= 1u << b;
        }
        if (b > top_y[a]) {
            top_y[a] = b;
        }
        if (a > top_x) {
            top_x = a;
        }
    }
    for (i = top_x; i >= 0; --i) {
        if (started) {
            sum = sum * x;
        }
        if (top_y[i] >= 0) {
            float q = c[i][top_y[i]];
            for (j = top_y[i] - 1; j >= 0; --j) {
                q = q * y;
                if (seen[i] & (1u << j)) {
                    q = q + c[i][j];
                }
            }
            sum = started ? sum + q : q;
            started = 1;
        }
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
