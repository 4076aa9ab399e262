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
 * It never divides by sin(theta_p), but it does not stop adapting near theta_p = 0 either: there
 * e_k -> |tau_vsm|, so any VSM torque held at the bottom (friction, the user's push, the reference
 * offset) is integrated without bound (0.43 N m at theta_p = 0 gives 0.05 x 0.43 x 5000 = 108 N m
 * after 5 s at 1 ms).  Its fixed point |tau_vsm| / |sin theta_p| is Eq. 4.20's, singular at 0; and
 * for tau_pay < 0 the fixed point -|tau_vsm|/|sin theta_p| is unstable (the estimate runs to -inf).
 *
 * Bounded incremental estimate (used by the controller):
 *   - frozen (the previous estimate held, *frozen = 1) where |sin theta_p| < sin_min: there the
 *     payload's share of tau_vsm, tau_pay sin theta_p, is below the resolution of tau_vsm and the
 *     payload is not observable (the same guard as the static estimate, exo_params.payload_sin_min);
 *   - clamped to [0, tau_max]: tau_pay is a gravity amplitude (>= 0, the update compares magnitudes)
 *     and above the gain schedule's domain (x_max of the gain set) no gain is defined for it.
 * Where |sin theta_p| >= sin_min and the estimate stays inside [0, tau_max] it is the Appendix C
 * update exactly.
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
/* The Appendix C update as it ran (unbounded; winds up near theta_p = 0). */
float payload_update_incremental(payload_incremental *e, float tau_vsm, float theta_p, float gain);
/* The Appendix C update, frozen where |sin theta_p| < sin_min (*frozen = 1, may be NULL) and clamped
 * to [0, tau_max] (tau_max > 0; pass INFINITY for no upper bound). */
float payload_update_incremental_bounded(payload_incremental *e, float tau_vsm, float theta_p,
                                         float gain, float sin_min, float tau_max, int32_t *frozen);

#endif /* PAYLOAD_H */
