# Builds build/firmware.elf and build/firmware.bin with arm-none-eabi-gcc; no vendor SDK.
#   make                  replay input (force samples arrive over USART1 as tacwire raw-sample frames)
#   make INPUT=adc        ADC1 channel 0 (PA0) input, for a real fingertip
#   make OVERRUN=hold     re-send the previous state in a slot a late step missed (default: skip)
#   make WEIGHTS=flash    weight tables run from flash (5 wait states per ART line miss) instead of SRAM
#                         (copied from flash at reset); the default, in board.mk, is what the generator chose
CC := arm-none-eabi-gcc
OBJCOPY := arm-none-eabi-objcopy
SIZE := arm-none-eabi-size
INPUT ?= replay
OVERRUN ?= skip
-include board.mk
WEIGHTS ?= flash
ifeq ($(filter $(WEIGHTS),sram flash),)
$(error WEIGHTS=$(WEIGHTS): expected sram or flash)
endif
WEIGHTS_REGION := $(if $(filter sram,$(WEIGHTS)),RAM,FLASH)

CPU := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
CFLAGS := $(CPU) -std=c99 -O3 -g -Wall -Wextra -Werror -Wdouble-promotion -Wfloat-conversion \
          -ffreestanding -fno-builtin -ffunction-sections -fdata-sections -Iinclude -Ikernel -Itacwire
ifeq ($(INPUT),adc)
CFLAGS += -DFW_INPUT_ADC
else
CFLAGS += -DFW_INPUT_REPLAY
endif
ifeq ($(OVERRUN),hold)
CFLAGS += -DFW_OVERRUN_HOLD
endif
SRC := src/startup.c src/clock.c src/uart.c src/adc.c src/main.c kernel/tacmamba_step.c tacwire/tacwire.c
HDR := $(wildcard include/*.h kernel/*.h tacwire/*.h)

all: build/firmware.bin
	$(SIZE) build/firmware.elf

# the stamp records the placement of the last link, so that changing WEIGHTS relinks
build/weights.$(WEIGHTS):
	mkdir -p build
	rm -f build/weights.sram build/weights.flash
	printf 'REGION_ALIAS("WEIGHTS", %s);\n' $(WEIGHTS_REGION) > build/weights_placement.ld
	touch $@

build/firmware.elf: $(SRC) $(HDR) stm32f405.ld Makefile build/weights.$(WEIGHTS)
	mkdir -p build
	$(CC) $(CFLAGS) -nostdlib -Wl,--gc-sections -Wl,-Map,build/firmware.map -Lbuild -T stm32f405.ld $(SRC) -lgcc -o $@

build/firmware.bin: build/firmware.elf
	$(OBJCOPY) -O binary $< $@

clean:
	rm -rf build

.PHONY: all clean
