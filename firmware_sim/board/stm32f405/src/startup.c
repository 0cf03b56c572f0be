/* Reset and the vector table (RM0090 table 61: 16 core exceptions + 82 STM32F405 interrupts). The reset handler
 * does what a vendor startup file does: copy .data from flash, zero .bss, enable the FPU, call main(). */
#include <stddef.h>
#include <stdint.h>

#include "stm32f405_regs.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void SysTick_Handler(void);
void USART1_IRQHandler(void);

/* gcc may emit calls to these under -ffreestanding; no libc is linked. */
void *memcpy(void *dst, const void *src, size_t n) {
    uint8_t *d = (uint8_t *)dst;
    const uint8_t *s = (const uint8_t *)src;
    while (n--) *d++ = *s++;
    return dst;
}

void *memset(void *dst, int c, size_t n) {
    uint8_t *d = (uint8_t *)dst;
    while (n--) *d++ = (uint8_t)c;
    return dst;
}

void Reset_Handler(void) {
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) *dst++ = *src++;
    for (uint32_t *dst = &_sbss; dst < &_ebss;) *dst++ = 0u;
    /* CP10/CP11 full access: the build uses the hard-float ABI (the kernel itself has no float code) */
    SCB_CPACR |= 0xFu << 20;
    __asm volatile("dsb\n isb");
    main();
    for (;;) {
    }
}

/* An unexpected exception stops the board; the host sees the state frames stop and reports it. */
void Default_Handler(void) {
    for (;;) {
    }
}

#define N_IRQ 82
typedef void (*vector_t)(void);

__attribute__((section(".isr_vector"), used)) const vector_t vector_table[16 + N_IRQ] = {
    [0] = (vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = Default_Handler,  /* NMI */
    [3] = Default_Handler,  /* HardFault */
    [4] = Default_Handler,  /* MemManage */
    [5] = Default_Handler,  /* BusFault */
    [6] = Default_Handler,  /* UsageFault */
    [11] = Default_Handler, /* SVCall */
    [14] = Default_Handler, /* PendSV */
    [15] = SysTick_Handler,
    [16 + USART1_IRQN] = USART1_IRQHandler,
};
