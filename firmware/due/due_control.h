/* The firmware's control step: the HAL boundary between the board and firmware/control.
 *
 * One C interface with two implementations: due_control.c maps it onto the controller
 * configurations of firmware/control (compiled from firmware/control/sources.txt, the list
 * the controller FMUs compile), and due_control_none.c builds the board alone (sensor
 * bring-up: calibrated readings in telemetry, arming refused).  The same file is compiled
 * for the host (tests, PIL reference) and for the Cortex-M3 (firmware, PIL target), so
 * the layouts below use fixed-width members in an order with no padding on either ABI.
 */
#ifndef DUE_CONTROL_H
#define DUE_CONTROL_H

#include <stdint.h>

/* What the board reads in one step (raw counts, docs/architecture.md, contract 4). */
struct due_hal_in {
    int32_t motor_counts;  /* TC0 quadrature position count */
    int32_t loadcell_raw;  /* HX711 24-bit reading, sign-extended (latest) */
    uint16_t arm_adc;      /* A0, 12 bit */
    uint8_t loadcell_new;  /* 1 when loadcell_raw is a sample not seen before */
    uint8_t reserved;
};

/* What the board writes, and the internal signals telemetry carries. */
struct due_hal_out {
    float i_cmd;       /* A, saturated current command */
    float theta_p;     /* rad */
    float theta_m_n;   /* rad, theta_m / n */
    float theta_ref;   /* rad */
    float dtheta_p;    /* rad/s */
    float dtheta_m;    /* rad/s, motor velocity omega_m (frame of theta_m) */
    float tau_act;     /* N m */
    float tau_vsm;     /* N m */
    float k_vsm;       /* N m/rad */
    float tau_pay;     /* N m */
    uint32_t faults;   /* the control library's latched fault flags (0 = none) */
    uint16_t duty;     /* PWM compare value 0..4095 */
    uint8_t dir;       /* 1 positive current */
    uint8_t enable;    /* 1 motor enabled (the board ANDs it with its own safety) */
};

/* Tunable parameters (command channel). */
struct due_params {
    float m_a, b_a, g_a; /* admittance filter, Eq. 5.1 */
    float advantage;     /* k_0 */
    uint32_t mode;       /* controller configuration, 0..due_control_mode_count()-1 */
};

/* 1 if built with firmware/control. */
int due_control_present(void);
/* Number of selectable modes (controller configurations). */
uint32_t due_control_mode_count(void);
/* Defaults of the parameters (the thesis' values). */
void due_control_default_params(struct due_params *p);
/* (Re)initialise the controller of p->mode at sample period ts [s] with that mode's
 * preset; writes the preset's admittance and advantage back into p.  0 on bad input. */
int due_control_init(struct due_params *p, float ts);
/* Change admittance and advantage without resetting the controller state; 0 (and no
 * change) if the controller's own validation rejects them. */
int due_control_set_params(const struct due_params *p);
/* One control step. */
void due_control_step(const struct due_hal_in *in, struct due_hal_out *out);

/* Layout check for the host side (ctypes) and the PIL loader. */
extern const uint32_t due_hal_in_size;
extern const uint32_t due_hal_out_size;
extern const uint32_t due_params_size;

#endif /* DUE_CONTROL_H */
