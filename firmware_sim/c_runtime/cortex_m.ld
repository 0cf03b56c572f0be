/* Memory map of the emulated MCU: fw_memory.ld, written per build by firmware_sim.cross_build, holds the
   profile's part (MEMORY: FLASH at its flash base, RAM = the SRAM holding .data, .bss and the stack) and
   REGION_ALIAS("WEIGHTS", RAM or FLASH): where the weight tables (.tm_weights.*, c_codegen) live. In RAM they
   are loaded from flash and copied by fw_reset; in flash their load and run addresses coincide.
   The entry table (.fw_entry) sits first in flash so the harness finds it without parsing ELF. */
INCLUDE fw_memory.ld
ENTRY(fw_reset)
SECTIONS
{
  .text : {
    KEEP(*(.fw_entry))
    *(.text*)
    *(.rodata*)
    . = ALIGN(8);
  } > FLASH
  .tm_weights : ALIGN(8) {
    _sweights = .;
    *(.tm_weights.*)
    . = ALIGN(8);
    _eweights = .;
  } > WEIGHTS AT > FLASH
  _siweights = LOADADDR(.tm_weights);
  _weights_copy_bytes = ADDR(.tm_weights) != LOADADDR(.tm_weights) ? SIZEOF(.tm_weights) : 0;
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
