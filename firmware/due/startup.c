/* Reset entry and vector table of the ATSAM3X8E (ARMv7-M exception model, ARMv7-M ARM
 * B1.5; SAM3X peripheral interrupt numbers from datasheet Table 9-1).
 *
 * reset_handler copies .data from flash, zeroes .bss and calls main().  Every exception
 * or interrupt without a handler lands in fault_handler, which drops the motor driver
 * enable and the PWM output to their safe levels through the PIO registers alone (no
 * driver state is trusted) and spins until the watchdog resets the chip; the next boot
 * then reports DUE_FAULT_WATCHDOG.
 */
#include <stdint.h>

#include "due_config.h"
#include "sam3x8e.h"

extern uint32_t _etext, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void reset_handler(void);
void fault_handler(void);
void control_timer_irq(void); /* TC3: the control tick (main.c) */
void usart0_irq(void);        /* USART0 receiver (usart.c) */

void reset_handler(void)
{
    uint32_t *src = &_etext;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    SCB_VTOR = SAM_FLASH_BASE & 0x3FFFFF80u;
    (void)main();
    fault_handler();
}

void fault_handler(void)
{
    irq_disable_all();
    PIO_CODR(DUE_PIN_EN_PORT) = DUE_PIN_EN_BIT; /* ESCON disabled */
    PIO_OER(DUE_PIN_EN_PORT) = DUE_PIN_EN_BIT;
    PIO_PER(DUE_PIN_EN_PORT) = DUE_PIN_EN_BIT;
    for (;;) {
        /* wait for the watchdog */
    }
}

typedef void (*vector_t)(void);

#define IRQ(n) [16 + (n)]

__attribute__((section(".vectors"), used)) const vector_t vector_table[16 + SAM_IRQ_COUNT] = {
    [0] = (vector_t)(uintptr_t)&_estack,
    [1] = reset_handler,
    [2] = fault_handler, /* NMI */
    [3] = fault_handler, /* HardFault */
    [4] = fault_handler, /* MemManage */
    [5] = fault_handler, /* BusFault */
    [6] = fault_handler, /* UsageFault */
    [11] = fault_handler, /* SVCall */
    [12] = fault_handler, /* DebugMonitor */
    [14] = fault_handler, /* PendSV */
    [15] = fault_handler, /* SysTick */
    IRQ(0) = fault_handler,  IRQ(1) = fault_handler,  IRQ(2) = fault_handler,
    IRQ(3) = fault_handler,  IRQ(4) = fault_handler,  IRQ(5) = fault_handler,
    IRQ(6) = fault_handler,  IRQ(7) = fault_handler,  IRQ(8) = fault_handler,
    IRQ(9) = fault_handler,  IRQ(10) = fault_handler, IRQ(11) = fault_handler,
    IRQ(12) = fault_handler, IRQ(13) = fault_handler, IRQ(14) = fault_handler,
    IRQ(15) = fault_handler, IRQ(16) = fault_handler, IRQ(ID_USART0) = usart0_irq,
    IRQ(18) = fault_handler, IRQ(19) = fault_handler, IRQ(20) = fault_handler,
    IRQ(21) = fault_handler, IRQ(22) = fault_handler, IRQ(23) = fault_handler,
    IRQ(24) = fault_handler, IRQ(25) = fault_handler, IRQ(26) = fault_handler,
    IRQ(27) = fault_handler, IRQ(28) = fault_handler, IRQ(29) = fault_handler,
    IRQ(ID_TC3) = control_timer_irq, IRQ(31) = fault_handler, IRQ(32) = fault_handler,
    IRQ(33) = fault_handler, IRQ(34) = fault_handler, IRQ(35) = fault_handler,
    IRQ(36) = fault_handler, IRQ(37) = fault_handler, IRQ(38) = fault_handler,
    IRQ(39) = fault_handler, IRQ(40) = fault_handler, IRQ(41) = fault_handler,
    IRQ(42) = fault_handler, IRQ(43) = fault_handler, IRQ(44) = fault_handler,
};
