/* Sensor drivers: motor quadrature encoder (TC0 QDEC), arm encoder (ADC), HX711. */
#include "due_board.h"
#include "due_config.h"
#include "sam3x8e.h"

/* ---- quadrature decoder (datasheet 36.6.14) --------------------------------------- */
#define QDEC_TC TC_CH(TC0_BASE, 0)

void board_qdec_init(void)
{
    pmc_enable_peripheral(ID_PIOB);
    pmc_enable_peripheral(ID_TC0);
    /* TIOA0 (PB25) and TIOB0 (PB27) to peripheral B, pull-ups on (open-collector
     * encoder outputs tolerate them; an assumption about the wiring). */
    PIO_ABSR(PIOB_BASE) |= DUE_PIN_QA_BIT | DUE_PIN_QB_BIT;
    PIO_PDR(PIOB_BASE) = DUE_PIN_QA_BIT | DUE_PIN_QB_BIT;
    PIO_PUER(PIOB_BASE) = DUE_PIN_QA_BIT | DUE_PIN_QB_BIT;
    /* Channel 0 counts the decoder's edges from XC0 in capture mode; position mode,
     * edges of both phases (x4 counting, as the thesis' Encoder library), glitch filter
     * of (MAXFILT + 1) MCK periods = 17 / 84 MHz = 0.2 us. */
    TC_CMR(QDEC_TC) = TC_CMR_TCCLKS_XC0;
    TC_BMR(TC0_BASE) = TC_BMR_QDEN | TC_BMR_POSEN | TC_BMR_EDGPHA | TC_BMR_FILTER |
                       TC_BMR_MAXFILT(16);
    TC_QIDR(TC0_BASE) = 0xFFFFFFFFu;
    (void)TC_QISR(TC0_BASE);
    TC_CCR(QDEC_TC) = TC_CCR_CLKEN | TC_CCR_SWTRG; /* SWTRG resets the count to 0 */
}

int32_t board_qdec_count(void) { return (int32_t)TC_CV(QDEC_TC); }

int board_qdec_error(void) { return (TC_QISR(TC0_BASE) & TC_QISR_QERR) ? 1 : 0; }

/* ---- ADC (datasheet 43.6, 43.7) ----------------------------------------------------- */
void board_adc_init(void)
{
    pmc_enable_peripheral(ID_ADC);
    ADC_CR = ADC_CR_SWRST;
    /* ADCClock = MCK / ((PRESCAL + 1) 2) = 21 MHz (<= 22 MHz); start-up 512 periods;
     * tracking (TRACKTIM + 1) = 16 periods for the RMB20 output impedance. */
    ADC_MR = ADC_MR_PRESCAL(1) | ADC_MR_STARTUP(8) | ADC_MR_SETTLING(3) | ADC_MR_TRACKTIM(15) |
             ADC_MR_TRANSFER(1);
    ADC_CHDR = 0xFFFFu;
    ADC_CHER = 1u << DUE_ADC_CHANNEL;
}

void board_adc_start(void) { ADC_CR = ADC_CR_START; }

int board_adc_read(uint16_t *code)
{
    /* One conversion is about 20 ADC clocks (1 us); give up after 20 us. */
    uint32_t t0 = board_cycles();
    while (!(ADC_ISR & (1u << DUE_ADC_CHANNEL))) {
        if (board_cycles() - t0 > 20u * (DUE_MCK_HZ / 1000000u)) {
            return 0;
        }
    }
    *code = (uint16_t)(ADC_CDR(DUE_ADC_CHANNEL) & 0xFFFu);
    return 1;
}

/* ---- HX711 (Avia Semiconductor HX711 datasheet: serial interface) --------------------
 * DOUT low means a conversion is ready; 24 PD_SCK pulses shift it out MSB first (DOUT
 * changes on the rising edge, valid 0.1 us later); a 25th pulse selects channel A, gain
 * 128 for the next conversion.  PD_SCK high must stay below 60 us or the chip powers
 * down, so each high phase runs with interrupts masked (about 1 us: the control tick is
 * delayed by at most that). */
static void delay_cycles(uint32_t n)
{
    uint32_t t0 = board_cycles();
    while (board_cycles() - t0 < n) {
    }
}

#define HX_HALF_PERIOD_CYCLES 84u /* 1 us at 84 MHz (datasheet: >= 0.2 us) */

void board_hx711_init(void)
{
    pmc_enable_peripheral(ID_PIOA);
    pmc_enable_peripheral(ID_PIOC);
    PIO_CODR(DUE_PIN_HX_SCK_PORT) = DUE_PIN_HX_SCK_BIT;
    PIO_OER(DUE_PIN_HX_SCK_PORT) = DUE_PIN_HX_SCK_BIT;
    PIO_PER(DUE_PIN_HX_SCK_PORT) = DUE_PIN_HX_SCK_BIT;
    PIO_ODR(DUE_PIN_HX_DOUT_PORT) = DUE_PIN_HX_DOUT_BIT;
    PIO_PER(DUE_PIN_HX_DOUT_PORT) = DUE_PIN_HX_DOUT_BIT;
    PIO_PUDR(DUE_PIN_HX_DOUT_PORT) = DUE_PIN_HX_DOUT_BIT;
}

int board_hx711_ready(void) { return (PIO_PDSR(DUE_PIN_HX_DOUT_PORT) & DUE_PIN_HX_DOUT_BIT) == 0u; }

static int hx711_pulse(void)
{
    uint32_t pm = irq_save();
    PIO_SODR(DUE_PIN_HX_SCK_PORT) = DUE_PIN_HX_SCK_BIT;
    delay_cycles(HX_HALF_PERIOD_CYCLES);
    int bit = (PIO_PDSR(DUE_PIN_HX_DOUT_PORT) & DUE_PIN_HX_DOUT_BIT) ? 1 : 0;
    PIO_CODR(DUE_PIN_HX_SCK_PORT) = DUE_PIN_HX_SCK_BIT;
    irq_restore(pm);
    delay_cycles(HX_HALF_PERIOD_CYCLES);
    return bit;
}

int32_t board_hx711_read(void)
{
    uint32_t v = 0u;
    for (int i = 0; i < 24; ++i) {
        v = (v << 1) | (uint32_t)hx711_pulse();
    }
    (void)hx711_pulse(); /* 25th pulse: channel A, gain 128 next */
    if (v & 0x800000u) {
        v |= 0xFF000000u; /* sign-extend the 24-bit two's complement */
    }
    return (int32_t)v;
}
