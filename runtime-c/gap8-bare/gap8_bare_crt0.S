/* Start code of the GAP8 bare-metal build (nfc, runtime/gap8-bare).
 *
 * Every core enters at _start. A cluster core (cluster id 0 in mhartid[10:5]) takes the stack
 * of its core id at the top of L1 and runs nfc_bare_core_main. The fabric controller (any other
 * cluster id), where a simulator starts it first, writes _start as the boot address of the 8
 * cluster cores (cluster control 0x10200040 + 4 x core), sets their fetch enable (0x10200008)
 * and sleeps; core 0 of the cluster ends the run through the exit register. */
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
    li      t0, 0x10200040
    la      t1, _start
    li      t2, 8
2:  sw      t1, 0(t0)
    addi    t0, t0, 4
    addi    t2, t2, -1
    bnez    t2, 2b
    li      t0, 0x10200008
    li      t1, 0xff
    sw      t1, 0(t0)
3:  wfi
    j       3b
    .option pop
