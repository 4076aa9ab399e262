/* sensors.c - see sensors.h (thesis section 6.3, Appendix C). */
#include "sensors.h"

float sensors_apply_calibration(const sensors_calibration *cal, float raw)
{
    return cal->gain * raw + cal->offset;
}

void sensors_init_ewma(sensors_ewma *f, float alpha)
{
    f->alpha = alpha;
    f->y = 0.0f;
    f->initialised = 0;
}

float sensors_update_ewma(sensors_ewma *f, float x)
{
    if (!f->initialised) {
        f->y = x;
        f->initialised = 1;
    } else {
        f->y = f->alpha * x + (1.0f - f->alpha) * f->y;
    }
    return f->y;
}

void sensors_init_avgdiff(sensors_avgdiff *d, int32_t window)
{
    int32_t i;
    if (window < 1) {
        window = 1;
    }
    if (window > SENSORS_AVG_MAX) {
        window = SENSORS_AVG_MAX;
    }
    d->window = window;
    d->initialised = 0;
    for (i = 0; i < SENSORS_AVG_MAX; ++i) {
        d->avg[i] = 0.0f;
    }
}

float sensors_update_avgdiff(sensors_avgdiff *d, float x, float ts, float *avg_out)
{
    int32_t i;
    const int32_t n = d->window;
    float sum;
    float a;
    float v;

    if (!d->initialised) {
        for (i = 0; i < n; ++i) {
            d->avg[i] = x;
        }
        d->initialised = 1;
    }
    /* a_k = (x_k + a_{k-1} + ... + a_{k-N+1}) / N ; avg[0..N-2] hold a_{k-1}..a_{k-N+1} */
    sum = x;
    for (i = 0; i < n - 1; ++i) {
        sum += d->avg[i];
    }
    a = sum / (float)n;
    v = (a - d->avg[0]) / ts;
    for (i = n - 1; i > 0; --i) {
        d->avg[i] = d->avg[i - 1];
    }
    d->avg[0] = a;
    if (avg_out) {
        *avg_out = a;
    }
    return v;
}
