/* Board drivers of the fingertip firmware: clock, 100 Hz SysTick, USART1 with interrupt-driven RX/TX rings, ADC. */
#ifndef BOARD_H
#define BOARD_H

#include <stddef.h>
#include <stdint.h>

/* HSI 16 MHz -> PLL -> 168 MHz SYSCLK, APB1 42 MHz, APB2 84 MHz. Returns 1 if the PLL locked (0: still on HSI, as
 * under QEMU, whose RCC is not modelled and which runs the core at 168 MHz regardless). */
int clock_init(void);
/* SysTick at `rate_hz` from the core clock; its interrupt calls tick_isr(). */
void systick_init(uint32_t core_hz, uint32_t rate_hz);
void tick_isr(void);

void uart_init(uint32_t apb2_hz, uint32_t baud);
/* Queue `n` bytes for TX without waiting; 0 (nothing queued) if the TX ring cannot take all of them. */
int uart_write(const uint8_t *data, size_t n);
/* Move queued TX bytes to the USART while it takes them; uart_tx_pending() says whether any are left. */
void uart_poll_tx(void);
int uart_tx_pending(void);
/* One received byte from the RX ring; 0 if it is empty. */
int uart_read(uint8_t *byte);
/* Bytes lost because the RX ring was full (read and cleared). */
uint32_t uart_take_rx_overflow(void);

/* Bytes of stack used since boot: the painted RAM between .bss and the top of the stack that was touched. */
uint32_t stack_used_bytes(void);

void adc_init(void);
/* One software-triggered conversion of ADC1 channel 0 (PA0): the 12-bit code. */
int32_t adc_read(void);

#endif
