/* output_stage.h - motor command to the ESCON 50/5 (thesis sections 6.1.2, 6.2, Eq. 6.2, Appendix C).
 *
 *   I      = clamp(u, -I_max, +I_max)                 current command [A] (Appendix C: I_max = 5 A)
 *   dir    = 1 if I >= 0 else 0                       direction pin (high = positive current, theta_p+)
 *   counts = trunc((|I| / I_max + duty_offset) * full_scale), then counts <= duty_clamp
 *            (Eq. 6.2 with the 10 % offset that ESCON Studio maps to 0 A; Appendix C uses
 *            full_scale = 4095 and clamps at 4030 counts; the float-to-unsigned conversion truncates)
 *   duty   = counts / full_scale                      fraction 0..1 (the plant FMU's duty input)
 * With the 10 % offset the duty never falls below the ESCON's 1.59 % detection threshold while
 * enabled.  Disabled or safe state: enable = 0, I = 0, counts = trunc(duty_offset full_scale)
 * (the zero-current duty), dir = 1.
 */
#ifndef OUTPUT_STAGE_H
#define OUTPUT_STAGE_H

#include <stdint.h>

typedef struct {
    float I_max;          /* A, > 0 */
    float duty_offset;    /* 0.1 (section 6.1.2) */
    float full_scale;     /* 4095 counts (Appendix C) */
    float duty_clamp;     /* 4030 counts (Appendix C) */
} output_params;

typedef struct {
    float i_cmd;          /* saturated signed current command [A] (0 when disabled) */
    float i_duty;         /* signed current the duty encodes: dir * (duty - offset) * I_max [A] */
    float duty;           /* duty fraction 0..1 */
    int32_t duty_counts;  /* PWM compare value */
    int32_t dir;          /* 1 positive, 0 negative */
    int32_t enable;       /* 1 motor enabled */
    int32_t saturated;    /* 1 if |u| > I_max or the duty clamp was active */
} output_command;

void output_map_current(const output_params *p, float u, int32_t enable, output_command *out);
void output_set_safe(const output_params *p, output_command *out);

#endif /* OUTPUT_STAGE_H */
