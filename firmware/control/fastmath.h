/* fastmath.h - sine and cosine for the control step without libm's cost (firmware/control).
 *
 * On the Cortex-M3 (soft float) newlib's sinf/cosf reduce the argument in a general way and
 * evaluate higher-degree kernels; the control step needs sin(theta_p) and cos(theta_p) for
 * angles of a few radians.  Here:
 *   k = nearest integer to x 2/pi,  r = x - k pi/2  (Cody-Waite: pi/2 = P1 + P2 + P3, P1 and P2
 *       with 12 significant bits, so k P1 and k P2 are exact for |k| < 4096),  |r| <= pi/4;
 *   sin r = r + r^3 (s1 + s2 r^2 + s3 r^4)            (odd, degree 7)
 *   cos r = 1 + r^2 (c1 + c2 r^2 + c3 r^4 + c4 r^6)   (even, degree 8)
 *   then the quadrant k mod 4 selects +-sin r / +-cos r.
 * The coefficients are the minimax (least maximum absolute error) fits on [0, pi/4], computed
 * for this project (discrete minimax on 4000 Chebyshev points by linear programming), rounded to
 * float.  Accuracy (tests/test_control_fastmath.py, against float64 libm on the float input):
 * |error| <= 1.2e-7 absolute for |x| <= CTL_FAST_TRIG_MAX, i.e. within about 2 units in the last
 * place of values near 1 (newlib's float sinf/cosf are within 1).  Arguments beyond
 * CTL_FAST_TRIG_MAX, infinities and NaN are passed to libm's sinf/cosf.
 * Cost on the DUE: about 8 float multiplies and 7 adds per function (ctl_sincosf shares the
 * reduction: 13 multiplies, 11 adds for both), no division.
 */
#ifndef FASTMATH_H
#define FASTMATH_H

/* |x| up to which the fast reduction is used [rad] (|k| < 4096 with margin). */
#define CTL_FAST_TRIG_MAX 6000.0f

float ctl_sinf(float x);
float ctl_cosf(float x);
void ctl_sincosf(float x, float *s, float *c);

#endif /* FASTMATH_H */
