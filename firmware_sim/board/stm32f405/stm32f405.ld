/* STM32F405xG memory map (RM0090 section 2.3): 1 MB flash at 0x08000000, 128 KB SRAM1+SRAM2 at 0x20000000 and
 * 64 KB core-coupled RAM at 0x10000000 (192 KB in all). The stack grows down from the top of SRAM: QEMU 7's
 * netduinoplus2 does not map the CCM, and nothing here needs it (it stays free for a larger model's state). */
MEMORY
{
  FLASH (rx)   : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM (rwx)    : ORIGIN = 0x20000000, LENGTH = 128K
  CCMRAM (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}
ENTRY(Reset_Handler)
_estack = ORIGIN(RAM) + LENGTH(RAM);
SECTIONS
{
  .isr_vector : { KEEP(*(.isr_vector)) KEEP(*(.fw_entry)) } > FLASH
  .text : {
    *(.text*)
    *(.rodata*)
    *(.tm_weights.*)
    . = ALIGN(4);
  } > FLASH
  _sidata = LOADADDR(.data);
  .data : {
    . = ALIGN(4);
    _sdata = .;
    *(.data*)
    . = ALIGN(4);
    _edata = .;
  } > RAM AT > FLASH
  .bss (NOLOAD) : {
    . = ALIGN(4);
    _sbss = .;
    *(.bss*)
    *(COMMON)
    . = ALIGN(4);
    _ebss = .;
  } > RAM
  /DISCARD/ : { *(.ARM.exidx*) *(.comment) }
}
