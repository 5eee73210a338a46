/* Start code of the GAP8 bare-metal build (nfc, runtime/gap8-bare).
 *
 * The fabric controller enters at _start (the ELF's entry). A RI5CY core's boot address is the
 * base of its 256-byte vector table: it starts at boot address & ~0xFF, + 0x80 (the reset
 * vector), with 32 interrupt and exception vectors below it. So the fabric controller writes
 * nfc_cluster_vectors (256-byte aligned, its reset vector a jump to _start) as the boot address
 * of the 8 cluster cores (cluster control 0x10200040 + 4 x core), enables the cluster's shared
 * instruction cache (off at reset; 0x10201400, as PMSIS does on a chip), sets the cores' fetch
 * enable (0x10200008) and runs nfc_bare_fc_main, the micro-DMA's server, on a stack in its own
 * TCDM. A cluster core (cluster id 0 in mhartid[10:5]) takes the stack of its core id at the top
 * of L1 and runs nfc_bare_core_main; core 0 of the cluster ends the run through the exit
 * register. A trap on a cluster core exits with code 126. */
/* 2 KB of L1 per core (gap8_bare.ld reserves 8 x 2 KB) */
#define STACK_LOG2 11

    .section .text.start, "ax"
    .global _start
_start:
    .option push
    .option norelax
    .option arch, +zicsr
    csrr    t0, mhartid
    srli    t1, t0, 5
    andi    t1, t1, 0x3f
    bnez    t1, fabric_controller
    andi    t0, t0, 0x1f
    la      sp, __cluster_stack_top
    slli    t0, t0, STACK_LOG2
    sub     sp, sp, t0
    call    nfc_bare_core_main
1:  wfi
    j       1b

fabric_controller:
    li      t0, 0x10201400
    li      t1, -1
    sw      t1, 0(t0)
    li      t0, 0x10200040
    la      t1, nfc_cluster_vectors
    li      t2, 8
2:  sw      t1, 0(t0)
    addi    t0, t0, 4
    addi    t2, t2, -1
    bnez    t2, 2b
    li      t0, 0x10200008
    li      t1, 0xff
    sw      t1, 0(t0)
    /* then it serves the micro-DMA, on a stack at the top of its own TCDM (0x1B000000, 16 KB) */
    li      sp, 0x1B004000
    call    nfc_bare_fc_main
    .option pop

/* A program without a micro-DMA server (the simulator's micro-benchmarks) leaves the fabric
 * controller asleep: the runtime's nfc_bare_fc_main overrides this one. */
    .weak   nfc_bare_fc_main
nfc_bare_fc_main:
3:  wfi
    j       3b

/* The cluster cores' vector table: 32 trap vectors, then the reset vector at +0x80. Every
 * entry is a 4-byte jump (no compressed instructions), so the offsets are exact. */
    .section .text.vectors, "ax"
    .balign 256
    .global nfc_cluster_vectors
nfc_cluster_vectors:
    .option push
    .option norvc
    .rept 32
    j       cluster_trap
    .endr
    j       _start
    .option pop

cluster_trap:
    li      t0, 0x1A1040A0
    li      t1, 0x8000007E
    sw      t1, 0(t0)
4:  wfi
    j       4b
