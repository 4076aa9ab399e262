/* safety.c - see safety.h. */
#include "safety.h"

#include <math.h>

#include "ctl_common.h"

uint32_t safety_check_range(float x, float lo, float hi, uint32_t flag)
{
    return (x >= lo && x <= hi) ? 0u : flag;
}

uint32_t safety_check_abs(float x, float limit, uint32_t flag)
{
    return (fabsf(x) <= limit) ? 0u : flag;
}

uint32_t safety_check_finite(const float *v, int32_t n, uint32_t flag)
{
    int32_t i;
    for (i = 0; i < n; ++i) {
        if (!ctl_check_finite(v[i])) {
            return flag;
        }
    }
    return 0u;
}
