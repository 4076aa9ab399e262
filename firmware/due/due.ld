/* Linker script for the ATSAM3X8E on the Arduino DUE (datasheet 7, memory map).
 * Flash: 512 KB at 0x00080000 (two 256 KB banks, booted from when GPNVM1 selects flash,
 * which bossac -b sets).  SRAM: SRAM0 is mirrored at 0x20070000 directly below SRAM1 at
 * 0x20080000, so the 64 KB + 32 KB form one 96 KB region. */
ENTRY(reset_handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00080000, LENGTH = 512K
    RAM   (rwx) : ORIGIN = 0x20070000, LENGTH = 96K
}

/* Stack at the top of RAM; the link fails if data + bss + heap-less use leaves less. */
_stack_size = 4K;

SECTIONS
{
    .text :
    {
        . = ALIGN(4);
        KEEP(*(.vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx :
    {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > FLASH

    . = ALIGN(4);
    _etext = .;

    .data : AT (_etext)
    {
        . = ALIGN(4);
        _sdata = .;
        *(.ramfunc .ramfunc.*)
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM

    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        _sbss = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM

    .stack (NOLOAD) :
    {
        . = ALIGN(8);
        _sstack = .;
        . = . + _stack_size;
        . = ALIGN(8);
        _estack = .;
    } > RAM

    /DISCARD/ : { *(.ARM.attributes) }
}
