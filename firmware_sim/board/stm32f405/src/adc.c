/* ADC1 channel 0 (PA0), one software-triggered 12-bit conversion per tick: the force sensor of a real board. */
#include "board.h"
#include "stm32f405_regs.h"

#define EOC_POLLS 10000u

void adc_init(void) {
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN;
    RCC_APB2ENR |= RCC_APB2ENR_ADC1EN;
    GPIOA_MODER |= 3u << 0;      /* PA0 analog */
    ADC1_SMPR2 = 7u;             /* channel 0: 480 cycles sampling, for a high-impedance bridge amplifier */
    ADC1_SQR1 = 0u;              /* one conversion in the sequence */
    ADC1_SQR3 = 0u;              /* ... of channel 0 */
    ADC1_CR2 = ADC_CR2_ADON;
}

int32_t adc_read(void) {
    ADC1_CR2 |= ADC_CR2_SWSTART;
    for (uint32_t i = 0; i < EOC_POLLS && !(ADC1_SR & ADC_SR_EOC); i++) {
    }
    return (int32_t)(ADC1_DR & 0xFFFu);
}
