/* ctl_common.h - small shared helpers of the portable control library (firmware/control).
 *
 * docs/architecture.md, contract 3: C99, float arithmetic (1.0f literals), no globals,
 * no dynamic memory, no libc I/O.  Everything here is static inline so that each module
 * stays self-contained.
 */
#ifndef CTL_COMMON_H
#define CTL_COMMON_H

#include <math.h>
#include <stdint.h>

#define CTL_PI 3.14159265358979f

/* Clamp x into [lo, hi] (lo <= hi assumed).  A NaN x is returned unchanged: callers that must
 * not propagate NaN test ctl_check_finite first. */
static inline float ctl_clamp_float(float x, float lo, float hi)
{
    if (x < lo) {
        return lo;
    }
    if (x > hi) {
        return hi;
    }
    return x;
}

/* 1 if x is neither NaN nor +-inf: the IEEE 754 binary32 exponent field is not all ones.  The
 * same result as isfinite(x), tested on the bit pattern: with soft float (Cortex-M3) isfinite
 * compiles to library compares (about 60 cycles), this to a shift and a compare. */
static inline int ctl_check_finite(float x)
{
    union {
        float f;
        uint32_t u;
    } b;
    b.f = x;
    return ((b.u >> 23) & 0xFFu) != 0xFFu;
}

/* 1 if all n values are finite. */
static inline int ctl_check_all_finite(const float *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!ctl_check_finite(v[i])) {
            return 0;
        }
    }
    return 1;
}

/* Sign with sign(0) = +1, as the sign() helper of the thesis code (Appendix C). */
static inline float ctl_sign_float(float x)
{
    return (x < 0.0f) ? -1.0f : 1.0f;
}

#endif /* CTL_COMMON_H */
