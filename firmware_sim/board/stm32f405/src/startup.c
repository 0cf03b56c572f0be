/* Reset and the vector table (RM0090 table 61: 16 core exceptions + 82 STM32F405 interrupts). The reset handler
 * does what a vendor startup file does: copy the weight tables to SRAM (when the build placed them there) and
 * .data from flash, zero .bss, enable the FPU, call main(). */
#include <stddef.h>
#include <stdint.h>

#include "stm32f405_regs.h"

extern uint32_t _siweights, _sweights, _weights_copy_bytes, _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
#define STACK_PAINT 0xA5A5A5A5u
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

/* The linker script sets _weights_copy_bytes to the tables' size when they run from SRAM and to 0 when they stay
 * in flash; a symbol's address, so the compiler cannot fold the test away. */
static void init_memory(void) {
    const uint32_t *w = &_siweights;
    uint32_t *wd = &_sweights;
    for (uint32_t n = (uint32_t)(uintptr_t)&_weights_copy_bytes / 4u; n; n--) *wd++ = *w++;
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) *dst++ = *src++;
    for (uint32_t *dst = &_sbss; dst < &_ebss;) *dst++ = 0u;
}

void Reset_Handler(void) {
    init_memory();
    /* paint the free RAM below the stack so that stack_used_bytes() can find the high-water mark */
    uint32_t *sp;
    __asm volatile("mov %0, sp" : "=r"(sp));
    for (uint32_t *p = &_ebss; p < sp - 16; p++) *p = STACK_PAINT;
    /* CP10/CP11 full access: the build uses the hard-float ABI (the kernel itself has no float code) */
    SCB_CPACR |= 0xFu << 20;
    __asm volatile("dsb\n isb");
    main();
    for (;;) {
    }
}

uint32_t stack_used_bytes(void) {
    const uint32_t *p = &_ebss;
    while (p < &_estack && *p == STACK_PAINT) p++;
    return (uint32_t)((uintptr_t)&_estack - (uintptr_t)p);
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

/* The same entry table as the emulator harness's (firmware_sim/c_runtime/fw_runtime.c), right after the vector
 * table, so that firmware_sim's unicorn harness can call fw_tick() in this very binary and count its instructions:
 * one ELF for the board, QEMU and the instruction counts. The harness's reset only initialises memory (it must
 * return, unlike Reset_Handler). */
#include "fw_kernel.h"

static void harness_reset(void) { init_memory(); }

typedef struct {
    uint32_t magic, version;
    void (*reset)(void);
    void (*init)(void);
    int32_t (*tick)(void);
    const int16_t *out;
    uint32_t n_out, state_bytes;
    const uint32_t *ram_end;
    int32_t *in;
    uint32_t n_in;
} fw_entry_t;

__attribute__((section(".fw_entry"), used)) const fw_entry_t fw_entry = {
    0x544D4657u, 2u, harness_reset, fw_init, fw_tick, fw_out, FW_N_OUT, FW_STATE_BYTES, &_ebss, fw_in, FW_N_IN,
};
