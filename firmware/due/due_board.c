/* Clock, reset cause, watchdog, cycle counter and control timer. */
#include "due_board.h"

#include "due_config.h"
#include "sam3x8e.h"

void board_clock_init(void)
{
    /* Flash wait states before raising the clock (datasheet 18.4.1.1, 46.2: FWS = 4 at
     * 84 MHz, VDDCORE 1.8 V). */
    EEFC0_FMR = EEFC_FMR_FWS(4);
    EEFC1_FMR = EEFC_FMR_FWS(4);

    /* Main oscillator: start the 12 MHz crystal, then switch MAINCK to it (28.5.3). */
    if (!(CKGR_MOR & CKGR_MOR_MOSCSEL)) {
        CKGR_MOR = CKGR_MOR_KEY | CKGR_MOR_MOSCXTST(8) | CKGR_MOR_MOSCRCEN | CKGR_MOR_MOSCXTEN;
        while (!(PMC_SR & PMC_SR_MOSCXTS)) {
        }
    }
    CKGR_MOR = CKGR_MOR_KEY | CKGR_MOR_MOSCXTST(8) | CKGR_MOR_MOSCRCEN | CKGR_MOR_MOSCXTEN |
               CKGR_MOR_MOSCSEL;
    while (!(PMC_SR & PMC_SR_MOSCSELS)) {
    }
    /* MCK from MAINCK while the PLL starts (28.2.14: change PRES and CSS one at a time). */
    PMC_MCKR = (PMC_MCKR & ~PMC_MCKR_CSS_MSK) | PMC_MCKR_CSS_MAIN;
    while (!(PMC_SR & PMC_SR_MCKRDY)) {
    }
    /* PLLA = 12 MHz x (MULA + 1) / DIVA = 12 x 14 / 1 = 168 MHz. */
    CKGR_PLLAR = CKGR_PLLAR_ONE | CKGR_PLLAR_MULA(13) | CKGR_PLLAR_PLLACOUNT(0x3F) |
                 CKGR_PLLAR_DIVA(1);
    while (!(PMC_SR & PMC_SR_LOCKA)) {
    }
    PMC_MCKR = (PMC_MCKR & ~PMC_MCKR_PRES_MSK) | PMC_MCKR_PRES_CLK_2;
    while (!(PMC_SR & PMC_SR_MCKRDY)) {
    }
    PMC_MCKR = (PMC_MCKR & ~PMC_MCKR_CSS_MSK) | PMC_MCKR_CSS_PLLA;
    while (!(PMC_SR & PMC_SR_MCKRDY)) {
    }
}

int board_reset_was_watchdog(void)
{
    return RSTC_SR_RSTTYP(RSTC_SR) == RSTC_RSTTYP_WATCHDOG;
}

void board_watchdog_init(void)
{
    /* Reset on expiry; the window WDD = WDV allows a kick at any time; the counter
     * halts while a debugger halts the core. */
    WDT_MR = WDT_MR_WDV(DUE_WDT_WDV) | WDT_MR_WDD(DUE_WDT_WDV) | WDT_MR_WDRSTEN |
             WDT_MR_WDDBGHLT | WDT_MR_WDIDLEHLT;
}

void board_watchdog_kick(void) { WDT_CR = WDT_CR_KEY | WDT_CR_WDRSTT; }

void board_cycles_init(void)
{
    DEMCR |= DEMCR_TRCENA;
    DWT_CYCCNT = 0u;
    DWT_CTRL |= DWT_CTRL_CYCCNTENA;
}

#define CONTROL_TC TC_CH(TC1_BASE, 0)

void board_control_timer_init(uint32_t rate_hz)
{
    pmc_enable_peripheral(ID_TC3);
    TC_CCR(CONTROL_TC) = TC_CCR_CLKDIS;
    TC_IDR(CONTROL_TC) = 0xFFFFFFFFu;
    (void)TC_SR(CONTROL_TC);
    /* TIMER_CLOCK1 = MCK/2 = 42 MHz; RC = 42e6 / rate (42000 at 1 kHz, 210000 at 200 Hz). */
    TC_CMR(CONTROL_TC) = TC_CMR_TCCLKS_MCK2 | TC_CMR_WAVE | TC_CMR_WAVSEL_UP_RC;
    TC_RC(CONTROL_TC) = (DUE_MCK_HZ / 2u) / rate_hz;
    TC_IER(CONTROL_TC) = TC_SR_CPCS;
    nvic_set_priority(ID_TC3, DUE_PRIO_CONTROL);
    NVIC_ICPR(ID_TC3 >> 5) = 1u << (ID_TC3 & 31u);
    nvic_enable(ID_TC3);
    TC_CCR(CONTROL_TC) = TC_CCR_CLKEN | TC_CCR_SWTRG;
}

void board_control_timer_ack(void) { (void)TC_SR(CONTROL_TC); }

uint32_t board_control_timer_count(void) { return TC_CV(CONTROL_TC); }
