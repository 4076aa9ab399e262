/* fastmath.c - see fastmath.h. */
#include "fastmath.h"

#include <math.h>
#include <stdint.h>

#define TWO_OVER_PI 6.366197467e-01f
#define PIO2_1 1.5703125f              /* pi/2 to 12 significant bits */
#define PIO2_2 4.837512969970703125e-4f /* next 12 bits */
#define PIO2_3 7.549789415861596e-8f   /* pi/2 - PIO2_1 - PIO2_2 */

#define S1 -1.666666716e-01f
#define S2 8.333313279e-03f
#define S3 -1.966895943e-04f
#define C1 -5.000000000e-01f
#define C2 4.166666791e-02f
#define C3 -1.388860634e-03f
#define C4 2.460803989e-05f

/* r = x - k pi/2 and the quadrant k mod 4; needs |x| <= CTL_FAST_TRIG_MAX. */
static float reduce(float x, int32_t *quadrant)
{
    const float kf = x * TWO_OVER_PI;
    const int32_t k = (kf >= 0.0f) ? (int32_t)(kf + 0.5f) : (int32_t)(kf - 0.5f);
    const float kk = (float)k;
    *quadrant = k & 3;
    return ((x - kk * PIO2_1) - kk * PIO2_2) - kk * PIO2_3;
}

static float kernel_sin(float r, float t)
{
    return r + r * t * (S1 + t * (S2 + t * S3));
}

static float kernel_cos(float t)
{
    return 1.0f + t * (C1 + t * (C2 + t * (C3 + t * C4)));
}

float ctl_sinf(float x)
{
    int32_t q;
    float r, t;
    if (!(fabsf(x) <= CTL_FAST_TRIG_MAX)) {
        return sinf(x);
    }
    r = reduce(x, &q);
    t = r * r;
    switch (q) {
    case 0: return kernel_sin(r, t);
    case 1: return kernel_cos(t);
    case 2: return -kernel_sin(r, t);
    default: return -kernel_cos(t);
    }
}

float ctl_cosf(float x)
{
    int32_t q;
    float r, t;
    if (!(fabsf(x) <= CTL_FAST_TRIG_MAX)) {
        return cosf(x);
    }
    r = reduce(x, &q);
    t = r * r;
    switch (q) {
    case 0: return kernel_cos(t);
    case 1: return -kernel_sin(r, t);
    case 2: return -kernel_cos(t);
    default: return kernel_sin(r, t);
    }
}

void ctl_sincosf(float x, float *s, float *c)
{
    int32_t q;
    float r, t, sr, cr;
    if (!(fabsf(x) <= CTL_FAST_TRIG_MAX)) {
        *s = sinf(x);
        *c = cosf(x);
        return;
    }
    r = reduce(x, &q);
    t = r * r;
    sr = kernel_sin(r, t);
    cr = kernel_cos(t);
    switch (q) {
    case 0: *s = sr; *c = cr; break;
    case 1: *s = cr; *c = -sr; break;
    case 2: *s = -sr; *c = -cr; break;
    default: *s = -cr; *c = sr; break;
    }
}
