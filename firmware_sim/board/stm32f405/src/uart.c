/* USART1 on PA9 (TX) / PA10 (RX), 8N1: interrupt-driven RX into a ring, TX from a ring drained by the TXE
 * interrupt, so the 100 Hz loop never waits on the wire. QEMU 7's USART model raises no TXE interrupt (only RXNE),
 * so the main loop also drains the ring with uart_poll_tx() and stays awake while it is not empty. */
#include "board.h"
#include "stm32f405_regs.h"

#define RX_RING 1024u /* power of two */
#define TX_RING 2048u

static volatile uint8_t rx_buf[RX_RING], tx_buf[TX_RING];
static volatile uint32_t rx_head, rx_tail, tx_head, tx_tail, rx_overflow;

void uart_init(uint32_t apb2_hz, uint32_t baud) {
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN;
    RCC_APB2ENR |= RCC_APB2ENR_USART1EN;
    GPIOA_MODER = (GPIOA_MODER & ~((3u << 18) | (3u << 20))) | (2u << 18) | (2u << 20);
    GPIOA_AFRH = (GPIOA_AFRH & ~((0xFu << 4) | (0xFu << 8))) | (7u << 4) | (7u << 8);
    USART1_BRR = (apb2_hz + baud / 2u) / baud; /* oversampling by 16: BRR = f_ck / baud, rounded */
    USART1_CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    NVIC_ISER(USART1_IRQN / 32u) = 1u << (USART1_IRQN % 32u);
}

void USART1_IRQHandler(void) {
    uint32_t sr = USART1_SR;
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t b = (uint8_t)USART1_DR; /* reading DR clears RXNE and ORE */
        uint32_t next = (rx_head + 1u) & (RX_RING - 1u);
        if (next != rx_tail) {
            rx_buf[rx_head] = b;
            rx_head = next;
        } else {
            rx_overflow++;
        }
    }
    if ((USART1_CR1 & USART_CR1_TXEIE) && (sr & USART_SR_TXE)) {
        if (tx_tail != tx_head) {
            USART1_DR = tx_buf[tx_tail];
            tx_tail = (tx_tail + 1u) & (TX_RING - 1u);
        } else {
            USART1_CR1 &= ~USART_CR1_TXEIE;
        }
    }
}

int uart_write(const uint8_t *data, size_t n) {
    uint32_t used = (tx_head - tx_tail) & (TX_RING - 1u);
    if (n >= TX_RING - used) return 0;
    uint32_t h = tx_head;
    for (size_t i = 0; i < n; i++) {
        tx_buf[h] = data[i];
        h = (h + 1u) & (TX_RING - 1u);
    }
    irq_disable();
    tx_head = h;
    USART1_CR1 |= USART_CR1_TXEIE;
    irq_enable();
    return 1;
}

int uart_tx_pending(void) { return tx_head != tx_tail; }

void uart_poll_tx(void) {
    for (;;) {
        irq_disable(); /* the TXE interrupt pops the same ring */
        int sent = 0;
        if (tx_tail != tx_head && (USART1_SR & USART_SR_TXE)) {
            USART1_DR = tx_buf[tx_tail];
            tx_tail = (tx_tail + 1u) & (TX_RING - 1u);
            sent = 1;
        }
        irq_enable();
        if (!sent) return;
    }
}

int uart_read(uint8_t *byte) {
    if (rx_tail == rx_head) return 0;
    *byte = rx_buf[rx_tail];
    rx_tail = (rx_tail + 1u) & (RX_RING - 1u);
    return 1;
}

uint32_t uart_take_rx_overflow(void) {
    irq_disable();
    uint32_t n = rx_overflow;
    rx_overflow = 0u;
    irq_enable();
    return n;
}
