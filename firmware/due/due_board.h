/* ATSAM3X8E board drivers of the DUE firmware.  Register use cites the SAM3X datasheet
 * sections; pins and rates are in due_config.h. */
#ifndef DUE_BOARD_H
#define DUE_BOARD_H

#include <stdint.h>

/* Clock: main crystal, PLLA, MCK = 84 MHz, 4 flash wait states (datasheet 28.2.14,
 * 18.4.1.1: 5-cycle flash access at 84 MHz). */
void board_clock_init(void);

/* Reset cause: 1 if the last reset was the watchdog's (RSTC_SR.RSTTYP = 2). */
int board_reset_was_watchdog(void);

/* Watchdog: reset after DUE_WDT_WDV slow-clock/128 ticks without board_watchdog_kick()
 * (WDT_MR is write-once after reset, datasheet 15.4). */
void board_watchdog_init(void);
void board_watchdog_kick(void);

/* Cycle counter (DWT_CYCCNT) for measuring the control step on the board. */
void board_cycles_init(void);
static inline uint32_t board_cycles(void) { return *(volatile uint32_t *)0xE0001004u; }

/* Control tick: TC1 channel 0 (TC3, IRQ 30) in up-to-RC mode at DUE_CONTROL_HZ. */
void board_control_timer_init(uint32_t rate_hz);
void board_control_timer_ack(void);   /* read TC_SR to clear the RC compare flag */
uint32_t board_control_timer_count(void); /* counter value, MCK/2 ticks since the tick */

/* Motor quadrature encoder: TC0 in QDEC position mode, x4 (both edges of both phases). */
void board_qdec_init(void);
int32_t board_qdec_count(void);
int board_qdec_error(void); /* QERR seen since last call (contact bounce or a lost edge) */

/* Arm absolute encoder on A0 (ADC channel 7), 12 bit, software-started. */
void board_adc_init(void);
void board_adc_start(void);
int board_adc_read(uint16_t *code); /* waits for end of conversion; 0 on timeout */

/* HX711 load-cell amplifier, DOUT on pin 44, PD_SCK on pin 42, channel A gain 128. */
void board_hx711_init(void);
int board_hx711_ready(void);            /* DOUT low: a conversion is waiting */
int32_t board_hx711_read(void);         /* 24 bits + 1 gain pulse, sign-extended */

/* ESCON 50/5: PWM set value (pin 7), enable (pin 30), direction (pin 32).  The enable
 * output starts low (motor disabled) and the duty at the 10 % zero of Eq. 6.2. */
void board_escon_init(void);
void board_escon_write(uint16_t duty, int direction, int enable);

/* Telemetry link, USART0 at DUE_BAUD, transmit by PDC (no CPU time per byte), receive
 * into a ring buffer by interrupt. */
void board_usart_init(void);
int board_usart_tx_busy(void);
int board_usart_send(const uint8_t *data, uint32_t n); /* 0 if busy: frame dropped */
int board_usart_getc(uint8_t *c);                      /* 0 when nothing is waiting */
uint32_t board_usart_rx_errors(void);

#endif /* DUE_BOARD_H */
