/* Board safety state machine: arming, fault detection and latching.
 *
 * Portable C99 (host-tested).  The motor driver enable output is high only in state
 * DUE_ARMED; every fault latches, drops the state to DUE_FAULTED (enable low, zero
 * current) and stays latched until a CLEAR_FAULTS command finds the cause gone.  A fresh
 * boot is DISARMED; a boot after a watchdog reset starts with DUE_FAULT_WATCHDOG
 * latched.
 *
 * Fault codes (bit masks, reported in telemetry 'faults' and 'latched'):
 *   0x0001 WATCHDOG        the previous run ended in a watchdog reset (or a CPU fault
 *                          handler, which waits for the watchdog)
 *   0x0002 ARM_ENCODER     arm ADC code at a rail (below/above the plausible window:
 *                          open wire or short of the RMB20 analog output)
 *   0x0004 MOTOR_ENCODER   deflection |theta_m/n - theta_p| beyond its bound (slipped
 *                          or miscounting motor encoder), or quadrature error
 *   0x0008 LOADCELL_TIMEOUT no HX711 sample for longer than the timeout
 *   0x0010 LOADCELL_SAT    HX711 output at its saturation codes 0x7FFFFF / 0x800000
 *   0x0020 NOT_FINITE      NaN or infinity in a controller output or state
 *   0x0040 LIMIT           link angle outside its limits, or current command beyond I_max
 *   0x0080 OVERRUN         a control step did not finish within its period
 *   0x0100 ADC_TIMEOUT     the ADC conversion did not complete
 *   0x0200 CONTROLLER      the control library raised its own fault flag
 *   0x0400 NO_CONTROLLER   firmware built without firmware/control: arming refused
 */
#ifndef DUE_SAFETY_H
#define DUE_SAFETY_H

#include <stdint.h>

#define DUE_FAULT_WATCHDOG 0x0001u
#define DUE_FAULT_ARM_ENCODER 0x0002u
#define DUE_FAULT_MOTOR_ENCODER 0x0004u
#define DUE_FAULT_LOADCELL_TIMEOUT 0x0008u
#define DUE_FAULT_LOADCELL_SAT 0x0010u
#define DUE_FAULT_NOT_FINITE 0x0020u
#define DUE_FAULT_LIMIT 0x0040u
#define DUE_FAULT_OVERRUN 0x0080u
#define DUE_FAULT_ADC_TIMEOUT 0x0100u
#define DUE_FAULT_CONTROLLER 0x0200u
#define DUE_FAULT_NO_CONTROLLER 0x0400u

enum due_safety_state { DUE_DISARMED = 0, DUE_ARMED = 1, DUE_FAULTED = 2 };

/* Limits of the plausibility checks.  All values are assumptions (not in the seeds);
 * due_safety_limits_default() gives the ones the firmware uses and documents them. */
struct due_safety_limits {
    uint16_t adc_min, adc_max;        /* plausible arm ADC window */
    float theta_p_min, theta_p_max;   /* link angle limits, rad */
    float deflection_max;             /* |theta_m/n - theta_p| bound, rad */
    float i_max;                      /* current command bound, A */
    uint16_t loadcell_timeout_ms;     /* longest accepted HX711 sample age */
};

/* What the checks look at in one control step. */
struct due_safety_inputs {
    uint16_t arm_adc;
    int32_t loadcell_raw;
    uint16_t loadcell_age_ms;
    uint8_t loadcell_valid;  /* at least one sample since boot */
    uint8_t adc_timeout;     /* conversion did not finish */
    uint8_t qdec_error;      /* quadrature decoder reported an error */
    uint8_t overrun;         /* previous step overran its period */
    uint8_t controller_fault;
    float theta_p, theta_m_n;
    float i_cmd;
    float outputs_sum;       /* sum of controller outputs and states; NaN/inf propagates */
};

struct due_safety {
    enum due_safety_state state;
    uint16_t latched;
    uint16_t active; /* faults seen in the last check */
    uint8_t controller_present;
};

void due_safety_limits_default(struct due_safety_limits *lim);

/* Boot: DISARMED, or FAULT with WATCHDOG latched if the reset was a watchdog reset. */
void due_safety_init(struct due_safety *s, int watchdog_reset, int controller_present);

/* Evaluate the checks of one step; returns the faults active now.  New faults latch
 * and disarm. */
uint16_t due_safety_check(struct due_safety *s, const struct due_safety_limits *lim,
                      const struct due_safety_inputs *in);

/* Commands.  Return 1 when accepted. */
int due_safety_arm(struct due_safety *s);          /* only from DISARMED with nothing latched */
void due_safety_disarm(struct due_safety *s);      /* always; keeps latched faults */
int due_safety_clear(struct due_safety *s);        /* only when not armed and no fault active */

/* 1 if the motor driver may be enabled. */
int due_safety_motor_enabled(const struct due_safety *s);

#endif /* DUE_SAFETY_H */
