/* Bare-metal runtime of the emulated firmware image: the entry table the harness reads, the
 * reset routine a real startup file would run (copy the weight tables to SRAM when the build placed
 * them there, copy .data, zero .bss), and the two memory helpers gcc may emit calls to under
 * -ffreestanding. No libc, no libm, no heap. */
#include <stddef.h>
#include <stdint.h>

#include "fw_kernel.h"

extern uint32_t _siweights, _sweights, _weights_copy_bytes, _sidata, _sdata, _edata, _sbss, _ebss;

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

void fw_reset(void) {
    /* The linker script sets _weights_copy_bytes to the tables' size when they run from SRAM and to 0 when they
     * stay in flash; a symbol's address, so the compiler cannot fold the test away. */
    const uint32_t *w = &_siweights;
    uint32_t *wd = &_sweights;
    for (uint32_t n = (uint32_t)(uintptr_t)&_weights_copy_bytes / 4u; n; n--) *wd++ = *w++;
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) *dst++ = *src++;
    for (uint32_t *dst = &_sbss; dst < &_ebss;) *dst++ = 0u;
}

/* Layout read by firmware_sim.arm_emulator (all words little-endian): magic, version, fw_reset,
 * fw_init, fw_tick, out buffer, n_out, state bytes, bss end, in buffer, n_in. The harness writes the
 * tick's Q12 force samples to fw_in, calls fw_tick() and reads fw_out. */
typedef struct {
    uint32_t magic;
    uint32_t version;
    void (*reset)(void);
    void (*init)(void);
    int32_t (*tick)(void);
    const int16_t *out;
    uint32_t n_out;
    uint32_t state_bytes;
    const uint32_t *ram_end;
    int32_t *in;
    uint32_t n_in;
} fw_entry_t;

__attribute__((section(".fw_entry"), used)) const fw_entry_t fw_entry = {
    0x544D4657u, /* "WFMT" */
    2u,
    fw_reset,
    fw_init,
    fw_tick,
    fw_out,
    FW_N_OUT,
    FW_STATE_BYTES,
    &_ebss,
    fw_in,
    FW_N_IN,
};
