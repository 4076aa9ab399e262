/* ESCON 50/5 outputs: PWM set value on pin 7, enable on pin 30, direction on pin 32. */
#include "due_board.h"
#include "due_config.h"
#include "sam3x8e.h"

#define ESCON_PWM PWM_CH(DUE_PWM_CHANNEL)
#define DUTY_ZERO_COUNTS 409u /* trunc(0.1 * 4095): Eq. 6.2 zero current (section 6.1.2) */

void board_escon_init(void)
{
    pmc_enable_peripheral(ID_PIOC);
    pmc_enable_peripheral(ID_PIOD);
    pmc_enable_peripheral(ID_PWM);
    /* Enable low first: the motor stays disabled from the first instruction that
     * touches the pin (the pin floats with its pull-up before; the ESCON's enable input
     * is assumed to be configured active high, as Appendix C drives it). */
    PIO_CODR(DUE_PIN_EN_PORT) = DUE_PIN_EN_BIT;
    PIO_OER(DUE_PIN_EN_PORT) = DUE_PIN_EN_BIT;
    PIO_PER(DUE_PIN_EN_PORT) = DUE_PIN_EN_BIT;
    PIO_SODR(DUE_PIN_DIR_PORT) = DUE_PIN_DIR_BIT;
    PIO_OER(DUE_PIN_DIR_PORT) = DUE_PIN_DIR_BIT;
    PIO_PER(DUE_PIN_DIR_PORT) = DUE_PIN_DIR_BIT;

    /* PWM channel 6, CLKA = MCK / DIVA, left aligned, CPOL = 0.  Pin 7 is the low-side
     * output PWML6, the complement of OC6 (datasheet 38.6.2.6, dead time off): with
     * CPOL = 0 OC6 is low for CDTY counts, so PWML6 is high for CDTY / CPRD of the
     * period -- duty = CDTY / 4095 as Eq. 6.2 counts it. */
    PWM_DIS = 1u << DUE_PWM_CHANNEL;
    PWM_CLK = PWM_CLK_DIVA(DUE_PWM_DIVA) | PWM_CLK_PREA(0);
    PWM_CMR(ESCON_PWM) = PWM_CMR_CPRE_CLKA;
    PWM_CPRD(ESCON_PWM) = DUE_PWM_PERIOD;
    PWM_CDTY(ESCON_PWM) = DUTY_ZERO_COUNTS;
    PWM_ENA = 1u << DUE_PWM_CHANNEL;
    PIO_ABSR(DUE_PIN_PWM_PORT) |= DUE_PIN_PWM_BIT;
    PIO_PDR(DUE_PIN_PWM_PORT) = DUE_PIN_PWM_BIT;
}

void board_escon_write(uint16_t duty, int direction, int enable)
{
    if (duty > DUE_PWM_PERIOD) {
        duty = DUE_PWM_PERIOD;
    }
    if (!enable) {
        PIO_CODR(DUE_PIN_EN_PORT) = DUE_PIN_EN_BIT; /* disable before touching the rest */
        duty = DUTY_ZERO_COUNTS;
    }
    /* The new duty takes effect at the next PWM period (update register). */
    PWM_CDTYUPD(ESCON_PWM) = duty;
    if (direction) {
        PIO_SODR(DUE_PIN_DIR_PORT) = DUE_PIN_DIR_BIT;
    } else {
        PIO_CODR(DUE_PIN_DIR_PORT) = DUE_PIN_DIR_BIT;
    }
    if (enable) {
        PIO_SODR(DUE_PIN_EN_PORT) = DUE_PIN_EN_BIT;
    }
}
