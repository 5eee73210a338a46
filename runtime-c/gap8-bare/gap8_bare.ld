/* Linker script of the GAP8 bare-metal build (nfc, runtime/gap8-bare): GAP8's memory map, from
 * GreenWaves' gap_sdk archi headers (chips/gap/memory_map.h, properties.h). */
OUTPUT_ARCH(riscv)
ENTRY(_start)

MEMORY
{
    L1  (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
    L2  (rwx) : ORIGIN = 0x1C000000, LENGTH = 512K
    /* the plan's L3 and the weight image: L2 addresses past the chip's 512 KB, where the
     * cycle-level simulator holds HyperRAM and flash (on a chip: make gap8, PMSIS) */
    EXT (rw)  : ORIGIN = 0x1C080000, LENGTH = 64M
}

SECTIONS
{
    .text : {
        KEEP(*(.text.vectors))
        KEEP(*(.text.start))
        *(.text .text.*)
    } > L2
    .rodata : {
        *(.rodata .rodata.* .srodata .srodata.*)
    } > L2
    .data : {
        *(.data .data.* .sdata .sdata.*)
    } > L2
    .bss (NOLOAD) : {
        . = ALIGN(8);
        __bss_start = .;
        *(.bss .bss.* .sbss .sbss.* COMMON)
        . = ALIGN(8);
        __bss_end = .;
    } > L2
    .l1 (NOLOAD) : {
        *(.l1)
        . = ALIGN(16);
        __cluster_stacks = .;
        /* 2 KB per core (STACK_LOG2 in gap8_bare_crt0.S) */
        . += 8 * 2048;
        __cluster_stack_top = .;
    } > L1
    .ext.image : {
        *(.ext.image)
    } > EXT
    .ext (NOLOAD) : {
        *(.ext)
    } > EXT
    /DISCARD/ : { *(.comment) *(.riscv.attributes) }
}
