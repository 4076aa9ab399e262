/* Build-time configuration of the DUE firmware: rates, pins, link.
 *
 * Pins are the thesis' Appendix C pins (PWM 7, enable 30, direction 32, HX711 DOUT 44 and
 * SCK 42, arm encoder A0) mapped to SAM3X port bits through the Arduino DUE schematic.
 * The motor quadrature encoder pins are not in the seeds (the thesis used a software
 * Encoder library); this firmware uses the TC0 hardware quadrature decoder, whose
 * inputs TIOA0/TIOB0 are DUE pins 2 (PB25) and 13 (PB27) -- an assumption: wire
 * encoder A to pin 2 and B to pin 13.
 */
#ifndef DUE_CONFIG_H
#define DUE_CONFIG_H

/* Core clock: 12 MHz crystal, PLLA x14 / 1 = 168 MHz, MCK = PLLA / 2 = 84 MHz. */
#define DUE_MCK_HZ 84000000u

/* Control rate: 1 kHz default; `make firmware THESIS=1` builds the thesis' 200 Hz. */
#ifndef DUE_CONTROL_HZ
#define DUE_CONTROL_HZ 1000u
#endif

/* Telemetry link: USART0 (Serial1: TX1 pin 18 = PA11, RX1 pin 19 = PA10), 8N1.
 * 921600 baud from MCK needs the fractional divider: 84 MHz / (16 (5 + 6/8)) = 913043
 * baud, -0.93 %.  The DUE's programming port (UART through the ATmega16U2) has no
 * fractional divider (875 kbaud, -5 %) and the 16U2 cannot make 921600 either, so
 * telemetry needs a 3.3 V USB-serial adapter on pins 18/19. */
#define DUE_BAUD 921600u
#define DUE_USART_CD 5u
#define DUE_USART_FP 6u

/* Default telemetry decimation (every step at 1 kHz fits in 90 % of the link). */
#define DUE_DECIMATION_DEFAULT 1u

/* GS-LQR gain schedule: exo_params.gain_update_every (firmware/control/exo_controller.h).  The
 * four gain polynomials are evaluated one per sample in rotation, so each gain (and F, with K4)
 * is at most 4 samples old at 1 kHz; any N >= 4 has the same worst-case step cost (one
 * polynomial), so the smallest is used.  The scheduling variables (payload estimate, VSM
 * stiffness) move on the time scale of the arm motion (about 1 Hz), not of one sample.
 * 1 evaluates all four every sample, as the controller FMUs' default. */
#ifndef DUE_GAIN_UPDATE_EVERY
#define DUE_GAIN_UPDATE_EVERY 4
#endif

/* Watchdog: slow clock 32.768 kHz / 128 = 256 Hz; WDV 64 = 250 ms. */
#define DUE_WDT_WDV 64u

/* PWM for the ESCON 50/5 set value: channel 6 on pin 7 (PC23 = PWML6, peripheral B),
 * 12-bit (Eq. 6.2: P_res = 4096, counts 0..4095), CLKA = 84 MHz / 20 = 4.2 MHz, period
 * 4095 counts = 1.026 kHz (the Arduino analogWrite frequency, inside the ESCON's PWM
 * input range 10 Hz..5 kHz). */
#define DUE_PWM_CHANNEL 6u
#define DUE_PWM_DIVA 20u
#define DUE_PWM_PERIOD 4095u

/* Port bits (Arduino DUE pin -> SAM3X). */
#define DUE_PIN_PWM_PORT PIOC_BASE /* pin 7  = PC23, PWML6 */
#define DUE_PIN_PWM_BIT (1u << 23)
#define DUE_PIN_EN_PORT PIOD_BASE /* pin 30 = PD9 */
#define DUE_PIN_EN_BIT (1u << 9)
#define DUE_PIN_DIR_PORT PIOD_BASE /* pin 32 = PD10 */
#define DUE_PIN_DIR_BIT (1u << 10)
#define DUE_PIN_HX_DOUT_PORT PIOC_BASE /* pin 44 = PC19 */
#define DUE_PIN_HX_DOUT_BIT (1u << 19)
#define DUE_PIN_HX_SCK_PORT PIOA_BASE /* pin 42 = PA19 */
#define DUE_PIN_HX_SCK_BIT (1u << 19)
#define DUE_PIN_QA_BIT (1u << 25) /* pin 2  = PB25, TIOA0, peripheral B */
#define DUE_PIN_QB_BIT (1u << 27) /* pin 13 = PB27, TIOB0, peripheral B */
#define DUE_PIN_USART_TX_BIT (1u << 11) /* PA11 TXD0, peripheral A */
#define DUE_PIN_USART_RX_BIT (1u << 10) /* PA10 RXD0, peripheral A */
#define DUE_ADC_CHANNEL 7u /* A0 = PA16 = AD7 */

/* Interrupt priorities (0 highest): control tick above the USART receiver. */
#define DUE_PRIO_CONTROL 1u
#define DUE_PRIO_USART 3u

#endif /* DUE_CONFIG_H */
