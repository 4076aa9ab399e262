/* payload.h - model-based payload estimation (thesis section 4.3, Appendix C).
 *
 * The payload is a torque amplitude tau_pay [N m]: the gravity torque on the link is
 * tau_pay sin(theta_p) (theta_p = 0 hanging down).  In steady state tau_vsm = tau_pay,eff (Eq. 4.19).
 *
 * Static estimate (Eq. 4.20): tau_pay = tau_vsm / sin(theta_p).  Guard: when |sin theta_p| < sin_min
 * the division is ill-conditioned and the previous estimate is held (flag returned).
 *
 * Incremental estimate (Appendix C code):
 *   e_k = |tau_vsm| - |tau_pay,k-1 sin(theta_p)|,   tau_pay,k = tau_pay,k-1 + gain e_k   (code: gain 0.05)
 * It never divides by sin(theta_p); near theta_p = 0 it simply stops adapting.
 */
#ifndef PAYLOAD_H
#define PAYLOAD_H

#include <stdint.h>

/* Returns the Eq. 4.20 estimate, or `previous` if |sin theta_p| < sin_min; *guarded (may be NULL)
 * is set to 1 in that case, else 0. */
float payload_estimate_static(float tau_vsm, float theta_p, float sin_min, float previous,
                              int32_t *guarded);

typedef struct {
    float tau_pay; /* current estimate [N m] */
} payload_incremental;

void payload_init_incremental(payload_incremental *e, float tau_pay0);
float payload_update_incremental(payload_incremental *e, float tau_vsm, float theta_p, float gain);

#endif /* PAYLOAD_H */
