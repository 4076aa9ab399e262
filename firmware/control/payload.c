/* payload.c - see payload.h (thesis Eq. 4.20 and the Appendix C incremental estimator). */
#include "payload.h"

#include <math.h>

#include "ctl_common.h"
#include "fastmath.h"

float payload_estimate_static(float tau_vsm, float theta_p, float sin_min, float previous,
                              int32_t *guarded)
{
    const float s = ctl_sinf(theta_p);
    if (fabsf(s) < sin_min) {
        if (guarded) {
            *guarded = 1;
        }
        return previous;
    }
    if (guarded) {
        *guarded = 0;
    }
    return tau_vsm / s;
}

void payload_init_incremental(payload_incremental *e, float tau_pay0)
{
    e->tau_pay = tau_pay0;
}

float payload_update_incremental(payload_incremental *e, float tau_vsm, float theta_p, float gain)
{
    const float err = fabsf(tau_vsm) - fabsf(e->tau_pay * ctl_sinf(theta_p));
    e->tau_pay = e->tau_pay + gain * err;
    return e->tau_pay;
}

float payload_update_incremental_bounded(payload_incremental *e, float tau_vsm, float theta_p,
                                         float gain, float sin_min, float tau_max, int32_t *frozen)
{
    const int32_t hold = fabsf(ctl_sinf(theta_p)) < sin_min;
    if (frozen) {
        *frozen = hold;
    }
    if (!hold) {
        (void)payload_update_incremental(e, tau_vsm, theta_p, gain);
    }
    e->tau_pay = ctl_clamp_float(e->tau_pay, 0.0f, tau_max);
    return e->tau_pay;
}
