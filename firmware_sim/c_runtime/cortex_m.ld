/* Memory map of the emulated MCU (STM32F4-like): flash at 0x08000000, SRAM at 0x20000000.
   The entry table (.fw_entry) sits first in flash so the harness finds it without parsing ELF. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 192K
}
ENTRY(fw_reset)
SECTIONS
{
  .text : {
    KEEP(*(.fw_entry))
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
  /* the step markers' (address, step) table: kept for the emulator's step breakdown, not loaded */
  .tm_step_marks 0 (INFO) : { KEEP(*(.tm_step_marks)) }
  /DISCARD/ : { *(.ARM.exidx*) *(.comment) }
}
