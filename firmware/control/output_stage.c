/* output_stage.c - see output_stage.h (thesis Eq. 6.2, Appendix C). */
#include "output_stage.h"

#include <math.h>

#include "ctl_common.h"

void output_set_safe(const output_params *p, output_command *out)
{
    out->i_cmd = 0.0f;
    out->duty_counts = (int32_t)(p->duty_offset * p->full_scale);
    out->duty = (float)out->duty_counts / p->full_scale;
    out->i_duty = 0.0f;
    out->dir = 1;
    out->enable = 0;
    out->saturated = 0;
}

void output_map_current(const output_params *p, float u, int32_t enable, output_command *out)
{
    float I;
    float level;
    int32_t counts;

    if (!enable || !ctl_check_finite(u)) {
        output_set_safe(p, out);
        return;
    }
    I = ctl_clamp_float(u, -p->I_max, p->I_max);
    out->saturated = (I != u) ? 1 : 0;
    out->dir = (I >= 0.0f) ? 1 : 0;
    level = (fabsf(I) / p->I_max + p->duty_offset) * p->full_scale;
    counts = (int32_t)level; /* truncation toward zero, as the code's unsigned conversion */
    if ((float)counts >= p->duty_clamp) {
        counts = (int32_t)p->duty_clamp;
        out->saturated = 1;
    }
    out->duty_counts = counts;
    out->duty = (float)counts / p->full_scale;
    out->i_cmd = I;
    out->i_duty = (out->dir ? 1.0f : -1.0f) * (out->duty - p->duty_offset) * p->I_max;
    out->enable = 1;
}
