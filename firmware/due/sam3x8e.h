/* ATSAM3X8E register definitions used by the DUE firmware.
 *
 * Written for this project from the SAM3X/SAM3A datasheet (Atmel doc11057, section
 * numbers given per block) and the ARMv7-M Architecture Reference Manual for the core
 * registers.  Only what the firmware uses is defined; no vendor header is included.
 * Every register is a volatile 32-bit word at base + offset.
 */
#ifndef SAM3X8E_H
#define SAM3X8E_H

#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* ---- memory map (datasheet 7, Figure 7-1) ------------------------------------- */
#define SAM_FLASH_BASE 0x00080000u
#define SAM_FLASH_SIZE (512u * 1024u)
#define SAM_SRAM_BASE 0x20070000u /* SRAM0 mirror, contiguous with SRAM1 at 0x20080000 */
#define SAM_SRAM_SIZE (96u * 1024u)

/* ---- peripheral identifiers (datasheet 9.1, Table 9-1) ------------------------ */
#define ID_RSTC 1u
#define ID_UART 8u
#define ID_PIOA 11u
#define ID_PIOB 12u
#define ID_PIOC 13u
#define ID_PIOD 14u
#define ID_USART0 17u
#define ID_TC0 27u /* TC0 block channel 0 */
#define ID_TC1 28u
#define ID_TC2 29u
#define ID_TC3 30u /* TC1 block channel 0 */
#define ID_PWM 36u
#define ID_ADC 37u
#define SAM_IRQ_COUNT 45u /* peripheral interrupt lines 0..44 */

/* ---- Power Management Controller (datasheet 28.15) ----------------------------- */
#define PMC_BASE 0x400E0600u
#define PMC_PCER0 REG32(PMC_BASE + 0x010u)
#define PMC_PCSR0 REG32(PMC_BASE + 0x018u)
#define CKGR_MOR REG32(PMC_BASE + 0x020u)
#define CKGR_PLLAR REG32(PMC_BASE + 0x028u)
#define PMC_MCKR REG32(PMC_BASE + 0x030u)
#define PMC_SR REG32(PMC_BASE + 0x068u)
#define PMC_WPMR REG32(PMC_BASE + 0x0E4u)
#define PMC_PCER1 REG32(PMC_BASE + 0x100u)
#define PMC_PCSR1 REG32(PMC_BASE + 0x108u)

#define CKGR_MOR_MOSCXTEN (1u << 0)
#define CKGR_MOR_MOSCRCEN (1u << 3)
#define CKGR_MOR_MOSCXTST(v) (((uint32_t)(v) & 0xFFu) << 8)
#define CKGR_MOR_KEY (0x37u << 16)
#define CKGR_MOR_MOSCSEL (1u << 24)
#define CKGR_PLLAR_DIVA(v) ((uint32_t)(v) & 0xFFu)
#define CKGR_PLLAR_PLLACOUNT(v) (((uint32_t)(v) & 0x3Fu) << 8)
#define CKGR_PLLAR_MULA(v) (((uint32_t)(v) & 0x7FFu) << 16)
#define CKGR_PLLAR_ONE (1u << 29)
#define PMC_MCKR_CSS_MSK 0x3u
#define PMC_MCKR_CSS_MAIN 0x1u
#define PMC_MCKR_CSS_PLLA 0x2u
#define PMC_MCKR_PRES_MSK (0x7u << 4)
#define PMC_MCKR_PRES_CLK_2 (0x1u << 4)
#define PMC_SR_MOSCXTS (1u << 0)
#define PMC_SR_LOCKA (1u << 1)
#define PMC_SR_MCKRDY (1u << 3)
#define PMC_SR_MOSCSELS (1u << 16)

/* ---- Enhanced Embedded Flash Controllers (datasheet 18.5) ---------------------- */
#define EEFC0_FMR REG32(0x400E0A00u)
#define EEFC1_FMR REG32(0x400E0C00u)
#define EEFC_FMR_FWS(v) (((uint32_t)(v) & 0xFu) << 8)

/* ---- Reset Controller (datasheet 13.5) ----------------------------------------- */
#define RSTC_BASE 0x400E1A00u
#define RSTC_CR REG32(RSTC_BASE + 0x00u)
#define RSTC_SR REG32(RSTC_BASE + 0x04u)
#define RSTC_MR REG32(RSTC_BASE + 0x08u)
#define RSTC_SR_RSTTYP(sr) (((sr) >> 8) & 0x7u)
#define RSTC_RSTTYP_GENERAL 0u
#define RSTC_RSTTYP_BACKUP 1u
#define RSTC_RSTTYP_WATCHDOG 2u
#define RSTC_RSTTYP_SOFTWARE 3u
#define RSTC_RSTTYP_USER 4u
#define RSTC_KEY (0xA5u << 24)
#define RSTC_CR_PROCRST (1u << 0)
#define RSTC_CR_PERRST (1u << 2)

/* ---- Watchdog Timer (datasheet 15.5) -------------------------------------------- */
#define WDT_BASE 0x400E1A50u
#define WDT_CR REG32(WDT_BASE + 0x00u)
#define WDT_MR REG32(WDT_BASE + 0x04u)
#define WDT_SR REG32(WDT_BASE + 0x08u)
#define WDT_CR_WDRSTT (1u << 0)
#define WDT_CR_KEY (0xA5u << 24)
#define WDT_MR_WDV(v) ((uint32_t)(v) & 0xFFFu)
#define WDT_MR_WDRSTEN (1u << 13)
#define WDT_MR_WDDIS (1u << 15)
#define WDT_MR_WDD(v) (((uint32_t)(v) & 0xFFFu) << 16)
#define WDT_MR_WDDBGHLT (1u << 28)
#define WDT_MR_WDIDLEHLT (1u << 29)

/* ---- Parallel I/O controllers (datasheet 31.7) ---------------------------------- */
#define PIOA_BASE 0x400E0E00u
#define PIOB_BASE 0x400E1000u
#define PIOC_BASE 0x400E1200u
#define PIOD_BASE 0x400E1400u
#define PIO_PER(b) REG32((b) + 0x00u)
#define PIO_PDR(b) REG32((b) + 0x04u)
#define PIO_OER(b) REG32((b) + 0x10u)
#define PIO_ODR(b) REG32((b) + 0x14u)
#define PIO_IFER(b) REG32((b) + 0x20u)
#define PIO_SODR(b) REG32((b) + 0x30u)
#define PIO_CODR(b) REG32((b) + 0x34u)
#define PIO_ODSR(b) REG32((b) + 0x38u)
#define PIO_PDSR(b) REG32((b) + 0x3Cu)
#define PIO_IDR(b) REG32((b) + 0x44u)
#define PIO_PUDR(b) REG32((b) + 0x60u)
#define PIO_PUER(b) REG32((b) + 0x64u)
#define PIO_ABSR(b) REG32((b) + 0x70u) /* 0 = peripheral A, 1 = peripheral B */

/* ---- Timer Counter blocks (datasheet 36.7) ------------------------------------- */
#define TC0_BASE 0x40080000u /* channels 0..2 */
#define TC1_BASE 0x40084000u /* channels 3..5 */
#define TC_CH(b, ch) ((b) + 0x40u * (uint32_t)(ch))
#define TC_CCR(c) REG32((c) + 0x00u)
#define TC_CMR(c) REG32((c) + 0x04u)
#define TC_CV(c) REG32((c) + 0x10u)
#define TC_RC(c) REG32((c) + 0x1Cu)
#define TC_SR(c) REG32((c) + 0x20u)
#define TC_IER(c) REG32((c) + 0x24u)
#define TC_IDR(c) REG32((c) + 0x28u)
#define TC_BMR(b) REG32((b) + 0xC4u)
#define TC_QIDR(b) REG32((b) + 0xCCu)
#define TC_QISR(b) REG32((b) + 0xD4u)
#define TC_WPMR(b) REG32((b) + 0xE4u)

#define TC_CCR_CLKEN (1u << 0)
#define TC_CCR_CLKDIS (1u << 1)
#define TC_CCR_SWTRG (1u << 2)
#define TC_CMR_TCCLKS_MCK2 0u /* TIMER_CLOCK1 = MCK/2 */
#define TC_CMR_TCCLKS_XC0 5u
#define TC_CMR_WAVSEL_UP_RC (2u << 13)
#define TC_CMR_WAVE (1u << 15)
#define TC_SR_CPCS (1u << 4)
#define TC_BMR_QDEN (1u << 8)
#define TC_BMR_POSEN (1u << 9)
#define TC_BMR_EDGPHA (1u << 12)
#define TC_BMR_FILTER (1u << 19)
#define TC_BMR_MAXFILT(v) (((uint32_t)(v) & 0x3Fu) << 20)
#define TC_QISR_DIRCHG (1u << 1)
#define TC_QISR_QERR (1u << 2)
#define TC_QISR_DIR (1u << 8)

/* ---- PWM controller (datasheet 38.7) -------------------------------------------- */
#define PWM_BASE 0x40094000u
#define PWM_CLK REG32(PWM_BASE + 0x000u)
#define PWM_ENA REG32(PWM_BASE + 0x004u)
#define PWM_DIS REG32(PWM_BASE + 0x008u)
#define PWM_SR REG32(PWM_BASE + 0x00Cu)
#define PWM_CH(ch) (PWM_BASE + 0x200u + 0x20u * (uint32_t)(ch))
#define PWM_CMR(c) REG32((c) + 0x00u)
#define PWM_CDTY(c) REG32((c) + 0x04u)
#define PWM_CDTYUPD(c) REG32((c) + 0x08u)
#define PWM_CPRD(c) REG32((c) + 0x0Cu)
#define PWM_CLK_DIVA(v) ((uint32_t)(v) & 0xFFu)
#define PWM_CLK_PREA(v) (((uint32_t)(v) & 0xFu) << 8)
#define PWM_CMR_CPRE_CLKA 0xBu

/* ---- ADC controller (datasheet 43.7) -------------------------------------------- */
#define ADC_BASE 0x400C0000u
#define ADC_CR REG32(ADC_BASE + 0x00u)
#define ADC_MR REG32(ADC_BASE + 0x04u)
#define ADC_CHER REG32(ADC_BASE + 0x10u)
#define ADC_CHDR REG32(ADC_BASE + 0x14u)
#define ADC_ISR REG32(ADC_BASE + 0x30u)
#define ADC_CDR(ch) REG32(ADC_BASE + 0x50u + 4u * (uint32_t)(ch))
#define ADC_CR_SWRST (1u << 0)
#define ADC_CR_START (1u << 1)
#define ADC_MR_PRESCAL(v) (((uint32_t)(v) & 0xFFu) << 8)
#define ADC_MR_STARTUP(v) (((uint32_t)(v) & 0xFu) << 16)
#define ADC_MR_SETTLING(v) (((uint32_t)(v) & 0x3u) << 20)
#define ADC_MR_TRACKTIM(v) (((uint32_t)(v) & 0xFu) << 24)
#define ADC_MR_TRANSFER(v) (((uint32_t)(v) & 0x3u) << 28)

/* ---- USART0 (datasheet 35.7) and its PDC channel (datasheet 26.5) ---------------- */
#define USART0_BASE 0x40098000u
#define US_CR REG32(USART0_BASE + 0x00u)
#define US_MR REG32(USART0_BASE + 0x04u)
#define US_IER REG32(USART0_BASE + 0x08u)
#define US_IDR REG32(USART0_BASE + 0x0Cu)
#define US_CSR REG32(USART0_BASE + 0x14u)
#define US_RHR REG32(USART0_BASE + 0x18u)
#define US_THR REG32(USART0_BASE + 0x1Cu)
#define US_BRGR REG32(USART0_BASE + 0x20u)
#define US_TPR REG32(USART0_BASE + 0x108u)
#define US_TCR REG32(USART0_BASE + 0x10Cu)
#define US_PTCR REG32(USART0_BASE + 0x120u)
#define US_CR_RSTRX (1u << 2)
#define US_CR_RSTTX (1u << 3)
#define US_CR_RXEN (1u << 4)
#define US_CR_TXEN (1u << 6)
#define US_CR_RSTSTA (1u << 8)
#define US_MR_CHRL_8 (3u << 6)
#define US_MR_PAR_NONE (4u << 9)
#define US_BRGR_CD(v) ((uint32_t)(v) & 0xFFFFu)
#define US_BRGR_FP(v) (((uint32_t)(v) & 0x7u) << 16)
#define US_CSR_RXRDY (1u << 0)
#define US_CSR_OVRE (1u << 5)
#define US_CSR_FRAME (1u << 6)
#define US_CSR_ENDTX (1u << 4)
#define US_IER_RXRDY (1u << 0)
#define PDC_PTCR_TXTEN (1u << 8)
#define PDC_PTCR_TXTDIS (1u << 9)

/* ---- Cortex-M3 core (ARMv7-M ARM B3.2, B3.4; DWT C1.8) -------------------------- */
#define NVIC_ISER(n) REG32(0xE000E100u + 4u * (uint32_t)(n))
#define NVIC_ICER(n) REG32(0xE000E180u + 4u * (uint32_t)(n))
#define NVIC_ICPR(n) REG32(0xE000E280u + 4u * (uint32_t)(n))
#define NVIC_IPR8(irq) (*(volatile uint8_t *)(uintptr_t)(0xE000E400u + (uint32_t)(irq)))
#define SCB_VTOR REG32(0xE000ED08u)
#define SCB_AIRCR REG32(0xE000ED0Cu)
#define SCB_CCR REG32(0xE000ED14u)
#define SCB_SHCSR REG32(0xE000ED24u)
#define SCB_CFSR REG32(0xE000ED28u)
#define SCB_AIRCR_VECTKEY (0x05FAu << 16)
#define SCB_AIRCR_SYSRESETREQ (1u << 2)
#define SCB_CCR_DIV_0_TRP (1u << 4)
#define SCB_SHCSR_USGFAULTENA (1u << 18)
#define SCB_SHCSR_BUSFAULTENA (1u << 17)
#define SCB_SHCSR_MEMFAULTENA (1u << 16)
#define DEMCR REG32(0xE000EDFCu)
#define DEMCR_TRCENA (1u << 24)
#define DWT_CTRL REG32(0xE0001000u)
#define DWT_CYCCNT REG32(0xE0001004u)
#define DWT_CTRL_CYCCNTENA (1u << 0)
#define SAM_NVIC_PRIO_BITS 4u /* SAM3X implements 4 priority bits */

static inline void nvic_enable(uint32_t irq) { NVIC_ISER(irq >> 5) = 1u << (irq & 31u); }
static inline void nvic_disable(uint32_t irq) { NVIC_ICER(irq >> 5) = 1u << (irq & 31u); }
static inline void nvic_set_priority(uint32_t irq, uint32_t prio)
{
    NVIC_IPR8(irq) = (uint8_t)((prio << (8u - SAM_NVIC_PRIO_BITS)) & 0xFFu);
}
static inline void pmc_enable_peripheral(uint32_t id)
{
    if (id < 32u) {
        PMC_PCER0 = 1u << id;
    } else {
        PMC_PCER1 = 1u << (id - 32u);
    }
}
static inline void irq_disable_all(void) { __asm volatile("cpsid i" ::: "memory"); }
static inline void irq_enable_all(void) { __asm volatile("cpsie i" ::: "memory"); }
static inline uint32_t irq_save(void)
{
    uint32_t primask;
    __asm volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask)::"memory");
    return primask;
}
static inline void irq_restore(uint32_t primask)
{
    __asm volatile("msr primask, %0" ::"r"(primask) : "memory");
}

#endif /* SAM3X8E_H */
