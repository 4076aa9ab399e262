/* sensors.h - sensor conversion of the exoskeleton (thesis section 6.3, Appendix C).
 *
 * Calibrations are linear: value = gain * raw + offset.
 *   arm encoder   theta_p [rad] : Eq. 6.3 0.001564 raw - 3.131;  Appendix C code 1.5201e-3 raw - 3.0754 (default)
 *   motor encoder theta_m [rad] : Eq. 6.5 -0.001802 raw + 2.179; Appendix C code -1.8021e-3 raw + 2.1791 (default)
 *   load cell     tau_act [N m] : Eq. 6.6 4.626e-5 raw + 0.2458 (default, as the plant FMU);
 *                 Appendix C code: HX711 (raw - tare)/21608.6891 N times lever 0.16 m, i.e.
 *                 gain 0.16/21608.6891 = 7.4044e-6 N m per count, offset -gain*tare.
 * theta_m is the motor angle in the frame where theta_m/n is the link angle (Eq. 6.4).
 *
 * Filters (per sample; time constants scale with the sample period):
 *   EWMA  y_k = alpha x_k + (1 - alpha) y_{k-1}, first sample y_0 = x_0 (Appendix C: Ewma, alpha 0.1
 *         on theta_p).
 *   Recursive averaging differentiator of Appendix C (arm: window 8, motor: window 2):
 *         a_k = (x_k + a_{k-1} + ... + a_{k-N+1}) / N   (the code averages the new sample with the
 *         N-1 previous AVERAGES, so it is a recursive smoother with unit DC gain, not an FIR mean),
 *         v_k = (a_k - a_{k-1}) / Ts.
 *         The history is primed with the first sample (the code started from zeros, which gives a
 *         start-up velocity spike of theta_p(0)/Ts; priming removes it).
 */
#ifndef SENSORS_H
#define SENSORS_H

#include <stdint.h>

typedef struct {
    float gain;   /* engineering units per count */
    float offset; /* engineering units */
} sensors_calibration;

typedef struct {
    float alpha;          /* 0 < alpha <= 1 */
    float y;              /* last output */
    int32_t initialised;  /* 0 until the first sample */
} sensors_ewma;

#define SENSORS_AVG_MAX 16

typedef struct {
    int32_t window;                 /* N, 1..SENSORS_AVG_MAX */
    int32_t initialised;
    float avg[SENSORS_AVG_MAX];     /* avg[0] newest average a_k, avg[i] = a_{k-i} */
} sensors_avgdiff;

/* value = gain * raw + offset */
float sensors_apply_calibration(const sensors_calibration *cal, float raw);

void sensors_init_ewma(sensors_ewma *f, float alpha);
float sensors_update_ewma(sensors_ewma *f, float x);

/* window is clamped to 1..SENSORS_AVG_MAX */
void sensors_init_avgdiff(sensors_avgdiff *d, int32_t window);
/* Feeds sample x; returns the derivative estimate v_k; *avg_out (may be NULL) receives a_k. */
float sensors_update_avgdiff(sensors_avgdiff *d, float x, float ts, float *avg_out);

#endif /* SENSORS_H */
