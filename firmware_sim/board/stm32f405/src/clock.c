/* Clock tree and the 100 Hz tick. */
#include "board.h"
#include "stm32f405_regs.h"

/* Each ready-bit poll gives up after this many reads (~1 ms at 16 MHz; the PLL locks in ~0.1 ms). */
#define READY_POLLS 20000u

static int wait_set(volatile uint32_t *reg, uint32_t mask, uint32_t want) {
    for (uint32_t i = 0; i < READY_POLLS; i++) {
        if ((*reg & mask) == want) return 1;
    }
    return 0;
}

int clock_init(void) {
    RCC_CR |= RCC_CR_HSION;
    if (!wait_set(&RCC_CR, RCC_CR_HSIRDY, RCC_CR_HSIRDY)) return 0;
    /* PLL from HSI (PLLSRC = 0): VCO in = 16 MHz / M(16) = 1 MHz, VCO = x N(336), SYSCLK = / P(2) = 168 MHz,
     * USB/SDIO = / Q(7) = 48 MHz (RM0090 section 7.3.2) */
    RCC_PLLCFGR = 16u | (336u << 6) | (0u << 16) | (7u << 24);
    RCC_CR |= RCC_CR_PLLON;
    if (!wait_set(&RCC_CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY)) return 0;
    FLASH_ACR = FLASH_ACR_168MHZ;
    RCC_CFGR = RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2 | RCC_CFGR_SW_PLL;
    return wait_set(&RCC_CFGR, RCC_CFGR_SWS_MASK, RCC_CFGR_SWS_PLL);
}

void systick_init(uint32_t core_hz, uint32_t rate_hz) {
    SYST_RVR = core_hz / rate_hz - 1u; /* 1 679 999 at 168 MHz / 100 Hz: within SysTick's 24 bits */
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_TICKINT | SYST_CSR_CLKSOURCE_CPU;
}

void SysTick_Handler(void) { tick_isr(); }
