/* USART0 telemetry link: PDC transmit, interrupt-driven receive ring buffer. */
#include <string.h>

#include "due_board.h"
#include "due_config.h"
#include "sam3x8e.h"

#define RX_SIZE 256u /* power of two */

static uint8_t tx_buf[256];
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint32_t rx_head, rx_tail, rx_errors;

void board_usart_init(void)
{
    pmc_enable_peripheral(ID_PIOA);
    pmc_enable_peripheral(ID_USART0);
    PIO_ABSR(PIOA_BASE) &= ~(DUE_PIN_USART_TX_BIT | DUE_PIN_USART_RX_BIT); /* peripheral A */
    PIO_PDR(PIOA_BASE) = DUE_PIN_USART_TX_BIT | DUE_PIN_USART_RX_BIT;
    PIO_PUER(PIOA_BASE) = DUE_PIN_USART_RX_BIT;
    US_PTCR = PDC_PTCR_TXTDIS;
    US_CR = US_CR_RSTRX | US_CR_RSTTX | US_CR_RSTSTA;
    US_IDR = 0xFFFFFFFFu;
    US_MR = US_MR_CHRL_8 | US_MR_PAR_NONE; /* normal mode, MCK, 1 stop bit, 16x */
    /* Baud = MCK / (16 (CD + FP/8)) (datasheet 35.7.1.2, fractional divider). */
    US_BRGR = US_BRGR_CD(DUE_USART_CD) | US_BRGR_FP(DUE_USART_FP);
    US_IER = US_IER_RXRDY;
    nvic_set_priority(ID_USART0, DUE_PRIO_USART);
    nvic_enable(ID_USART0);
    US_CR = US_CR_RXEN | US_CR_TXEN;
    US_PTCR = PDC_PTCR_TXTEN;
}

int board_usart_tx_busy(void) { return US_TCR != 0u; }

int board_usart_send(const uint8_t *data, uint32_t n)
{
    if (n == 0u || n > sizeof tx_buf || US_TCR != 0u) {
        return 0;
    }
    memcpy(tx_buf, data, n);
    US_TPR = (uint32_t)(uintptr_t)tx_buf;
    US_TCR = n; /* the PDC starts at once */
    return 1;
}

void usart0_irq(void);
void usart0_irq(void)
{
    uint32_t csr = US_CSR;
    if (csr & (US_CSR_OVRE | US_CSR_FRAME)) {
        rx_errors++;
        US_CR = US_CR_RSTSTA;
    }
    if (csr & US_CSR_RXRDY) {
        uint8_t c = (uint8_t)US_RHR;
        uint32_t next = (rx_head + 1u) & (RX_SIZE - 1u);
        if (next != rx_tail) {
            rx_buf[rx_head] = c;
            rx_head = next;
        } else {
            rx_errors++;
        }
    }
}

int board_usart_getc(uint8_t *c)
{
    if (rx_tail == rx_head) {
        return 0;
    }
    *c = rx_buf[rx_tail];
    rx_tail = (rx_tail + 1u) & (RX_SIZE - 1u);
    return 1;
}

uint32_t board_usart_rx_errors(void) { return rx_errors; }
