/* Linker script of the GAP8 bare-metal build (nfc, runtime/gap8-bare): GAP8's memory map, from
 * GreenWaves' gap_sdk archi headers (chips/gap/memory_map.h, properties.h). */
OUTPUT_ARCH(riscv)
ENTRY(_start)

MEMORY
{
    L1  (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
    L2  (rwx) : ORIGIN = 0x1C000000, LENGTH = 512K
    /* the weight image as the ELF carries it: L2 addresses past the chip's 512 KB that only
     * the cycle-level simulator has; construct copies it into HyperRAM through the micro-DMA
     * (on a chip: make gap8, PMSIS, the image in HyperFlash) */
    EXT (rw)  : ORIGIN = 0x1C080000, LENGTH = 64M
}

SECTIONS
{
    .text : {
        KEEP(*(.text.vectors))
        KEEP(*(.text.start))
        /* the code after the start code at a fixed alignment, so a change to the start code
         * does not move every loop against the icache's lines */
        . = ALIGN(64);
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
    /DISCARD/ : { *(.comment) *(.riscv.attributes) }
}
