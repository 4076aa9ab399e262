/* safety.h - fault codes and plausibility checks of the control library.
 *
 * Faults are bit flags; a controller latches them (they stay set until re-initialisation) and,
 * while any fault is set, holds its output in the safe state: motor disabled, zero current,
 * zero-current duty (output_set_safe).  Status bits are informative and do not stop the motor.
 */
#ifndef SAFETY_H
#define SAFETY_H

#include <stdint.h>

/* ---- faults (latched, output forced safe) ---- */
#define SAFETY_FAULT_INPUT_NONFINITE   0x0001u /* a HAL input is NaN or +-inf */
#define SAFETY_FAULT_RAW_RANGE         0x0002u /* raw count outside the converter's range */
#define SAFETY_FAULT_ARM_RANGE         0x0004u /* theta_p outside [theta_p_min, theta_p_max] */
#define SAFETY_FAULT_DEFLECTION        0x0008u /* |theta_d| > theta_d_max (VSM over-deflected) */
#define SAFETY_FAULT_INTERACTION       0x0010u /* |tau_act| > tau_act_max */
#define SAFETY_FAULT_SPEED             0x0020u /* |omega_p| > omega_p_max or |omega_m| > omega_m_max */
#define SAFETY_FAULT_COMPUTE_NONFINITE 0x0040u /* an internal signal became NaN or +-inf */
#define SAFETY_FAULT_PARAMS            0x0080u /* step called with invalid parameters */
#define SAFETY_FAULT_ESTIMATOR         0x0100u /* EKF covariance non-finite or not positive */
#define SAFETY_FAULT_PUSH_THROUGH      0x0200u /* VSA-MC coupler beyond 100 % deflection (slip) */

/* ---- status (not latched, informative) ---- */
#define SAFETY_STATUS_SATURATED        0x0001u /* current or duty clamp active */
#define SAFETY_STATUS_SCHEDULE_CLAMPED 0x0002u /* scheduling variables outside the gain-set domain */
#define SAFETY_STATUS_PAYLOAD_GUARD    0x0004u /* Eq. 4.20 guard near theta_p = 0 held the estimate */
#define SAFETY_STATUS_DISABLED         0x0008u /* output disabled by a fault */
#define SAFETY_STATUS_STIFFNESS_LIMIT  0x0010u /* VSA-MC: desired stiffness outside the range */

/* Returns `flag` if lo <= x <= hi is violated (NaN violates), else 0. */
uint32_t safety_check_range(float x, float lo, float hi, uint32_t flag);
/* Returns `flag` if |x| > limit or x is NaN, else 0. */
uint32_t safety_check_abs(float x, float limit, uint32_t flag);
/* Returns `flag` if any of the n values is not finite, else 0. */
uint32_t safety_check_finite(const float *v, int32_t n, uint32_t flag);

#endif /* SAFETY_H */
