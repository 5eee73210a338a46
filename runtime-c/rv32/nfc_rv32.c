/* rv32-qemu backend: runs the generated network on one emulated 32-bit RISC-V core
 * (qemu-system-riscv32 -machine virt, RV32IMAC, no Xpulp) and counts the instructions it retires.
 *
 * L1, L2 and L3 are static regions of the budgets' sizes in the emulated RAM (NFC_RV32_L1_BUDGET,
 * NFC_RV32_L2_BUDGET and NFC_RV32_L3_BUDGET, set by the generated Makefile); the runtime checks
 * every transfer against the planned sizes and guard bytes after each region after every layer.
 * DMA is a copy. The 8 cluster cores run one after another on the one hart, and each core's share
 * of every kernel is counted on its own: minstret is read around every kernel call and every
 * transfer, and the counts are summed per layer (nfc_profile_write writes them).
 *
 * Files (the weight image, inputs, outputs, dumps) go through semihosting, so qemu must run with
 * -semihosting-config enable=on,target=native. The program ends through the virt machine's test
 * finisher, which makes qemu exit with the program's status. */
#include "../nfc_runtime.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if !defined(NFC_RV32_L1_BUDGET) || !defined(NFC_RV32_L2_BUDGET) || !defined(NFC_RV32_L3_BUDGET)
#error "build with the generated Makefile (make rv32), which sets NFC_RV32_L1/L2/L3_BUDGET"
#endif

#define GUARD_BYTES 64
#define GUARD_VALUE 0xA5

/* the virt machine's SiFive test finisher: 0x5555 passes, (status << 16) | 0x3333 fails */
#define FINISHER_ADDRESS 0x100000u
#define FINISHER_PASS 0x5555u
#define FINISHER_FAIL 0x3333u

/* the memories, each followed by guard bytes */
static uint8_t l1_region[NFC_RV32_L1_BUDGET + GUARD_BYTES] __attribute__((aligned(8)));
static uint8_t l2_region[NFC_RV32_L2_BUDGET + GUARD_BYTES] __attribute__((aligned(8)));
static uint8_t l3_region[NFC_RV32_L3_BUDGET + GUARD_BYTES] __attribute__((aligned(8)));

static int current_core;

/* the counts of the inference running now, n_layers x (1 + NFC_CORES): a layer's DMA copies,
 * then each core's kernel share. A kernel counts to its own layer (nfc_call.layer), a copy to the
 * layer whose steps issue it (for a fused pair, the second layer). */
static uint64_t *profile;
static uint32_t profile_layers, dma_layer;
/* instructions a back-to-back pair of minstret reads retires, taken off every measurement */
static uint32_t read_cost;

/* minstret, the instructions retired (qemu counts them exactly under -icount shift=0) */
static inline uint32_t instret(void)
{
    uint32_t v;
    __asm__ volatile(".option push\n\t.option arch, +zicsr\n\tcsrr %0, minstret\n\t.option pop"
                     : "=r"(v));
    return v;
}

/* the 64-bit count, for totals that may pass 2^32 */
uint64_t nfc_rv32_instret(void);

uint64_t nfc_rv32_instret(void)
{
    uint32_t hi, lo, again;
    do {
        __asm__ volatile(".option push\n\t.option arch, +zicsr\n\tcsrr %0, minstreth\n\t.option pop"
                         : "=r"(hi));
        lo = instret();
        __asm__ volatile(".option push\n\t.option arch, +zicsr\n\tcsrr %0, minstreth\n\t.option pop"
                         : "=r"(again));
    } while (hi != again);
    return ((uint64_t)hi << 32) | lo;
}

static void finish(int status)
{
    volatile uint32_t *finisher = (volatile uint32_t *)(uintptr_t)FINISHER_ADDRESS;
    fflush(stdout);
    fflush(stderr);
    *finisher = status == 0 ? FINISHER_PASS : (((uint32_t)status & 0xffffu) << 16) | FINISHER_FAIL;
    for (;;) {
    }
}

/* The program's main is compiled as nfc_main (-Dmain=nfc_main): returning from main on the virt
 * machine does not stop qemu, so this main runs it and ends through the finisher. */
int nfc_main(int argc, char **argv);

int main(int argc, char **argv)
{
    uint32_t a = instret(), b = instret();
    read_cost = b - a;
    finish(nfc_main(argc, argv));
    return 0;
}

static int guards_intact(const uint8_t *region, uint32_t bytes)
{
    uint32_t i;
    for (i = 0; i < GUARD_BYTES; i++)
        if (region[bytes + i] != GUARD_VALUE)
            return 0;
    return 1;
}

int nfc_memory_init(nfc_memory *mem, const nfc_network *net)
{
    memset(mem, 0, sizeof *mem);
    if (net->l1_bytes > NFC_RV32_L1_BUDGET || net->l2_bytes > NFC_RV32_L2_BUDGET ||
        net->l3_bytes > NFC_RV32_L3_BUDGET) {
        fprintf(stderr, "nfc: %s needs L1 %u, L2 %u, L3 %u bytes; this build has %u, %u, %u\n",
                net->name, (unsigned)net->l1_bytes, (unsigned)net->l2_bytes, (unsigned)net->l3_bytes,
                (unsigned)NFC_RV32_L1_BUDGET, (unsigned)NFC_RV32_L2_BUDGET,
                (unsigned)NFC_RV32_L3_BUDGET);
        return 1;
    }
    mem->base[NFC_L1] = l1_region;
    mem->base[NFC_L2] = l2_region;
    mem->base[NFC_L3] = l3_region;
    mem->size[NFC_L1] = net->l1_bytes;
    mem->size[NFC_L2] = net->l2_bytes;
    mem->size[NFC_L3] = net->l3_bytes;
    mem->size[NFC_FLASH] = net->flash_bytes;
    mem->base[NFC_FLASH] = (uint8_t *)malloc(net->flash_bytes);
    profile = (uint64_t *)calloc(net->n_layers, sizeof *profile * (1 + NFC_CORES));
    profile_layers = net->n_layers;
    if (mem->base[NFC_FLASH] == NULL || profile == NULL) {
        nfc_memory_free(mem);
        return 1;
    }
    memset(l1_region + mem->size[NFC_L1], GUARD_VALUE, GUARD_BYTES);
    memset(l2_region + mem->size[NFC_L2], GUARD_VALUE, GUARD_BYTES);
    memset(l3_region + mem->size[NFC_L3], GUARD_VALUE, GUARD_BYTES);
    return 0;
}

void nfc_memory_free(nfc_memory *mem)
{
    free(mem->base[NFC_FLASH]);
    free(profile);
    profile = NULL;
    memset(mem, 0, sizeof *mem);
}

static uint64_t *profile_row(uint32_t layer)
{
    if (layer >= profile_layers)
        nfc_fail("a step names a layer the network does not have (corrupted step table)");
    return profile + (size_t)layer * (1 + NFC_CORES);
}

void nfc_dma_start(const nfc_dma *d, uint8_t *dst, const uint8_t *src, uint32_t token)
{
    uint32_t i, t0 = instret();
    (void)token;
    for (i = 0; i < d->chunks; i++)
        memcpy(dst + i * d->dst_stride, src + i * d->src_stride, d->chunk);
    profile_row(dma_layer)[0] += instret() - t0 - read_cost;
}

/* copies are synchronous here: every transfer is complete when nfc_dma_start returns */
void nfc_dma_wait(uint32_t engine, uint32_t token)
{
    (void)engine;
    (void)token;
}

void nfc_dma_wait_all(void) {}

void nfc_fork(void (*fn)(void *), void *arg)
{
    uint64_t *row = profile_row(((const nfc_call *)arg)->layer);
    for (current_core = 0; current_core < NFC_CORES; current_core++) {
        uint32_t t0 = instret();
        fn(arg);
        row[1 + current_core] += instret() - t0 - read_cost;
    }
    current_core = 0;
}

int nfc_core_id(void) { return current_core; }

uint32_t nfc_cycles(void) { return instret(); }

void nfc_fail(const char *what)
{
    fprintf(stderr, "nfc runtime: %s\n", what);
    finish(3);
}

int nfc_layer_done(const nfc_network *net, const nfc_memory *mem, uint32_t layer)
{
    int s;
    for (s = 0; s < NFC_FLASH; s++) {
        if (!guards_intact(mem->base[s], mem->size[s])) {
            char msg[256];
            snprintf(msg, sizeof msg,
                     "the guard bytes after %s (%u bytes) were overwritten during layer %u '%s'",
                     nfc_space_name((uint32_t)s), (unsigned)mem->size[s], (unsigned)layer,
                     net->layer_names[layer]);
            nfc_fail(msg);
            return 1;
        }
    }
    dma_layer = layer + 1;
    nfc_dump_layer(net, mem, layer);
    return 0;
}

static uint64_t run_total;

int nfc_run(const nfc_network *net, nfc_memory *mem, uint8_t *const *io)
{
    uint64_t t0;
    int rc;
    /* the profile is the last inference's */
    memset(profile, 0, sizeof *profile * (1 + NFC_CORES) * profile_layers);
    dma_layer = 0;
    t0 = nfc_rv32_instret();
    rc = nfc_exec(net, mem, io);
    run_total = nfc_rv32_instret() - t0;
    return rc;
}

int nfc_profile_write(const nfc_network *net, const char *path)
{
    FILE *f = fopen(path, "w");
    uint32_t l;
    int c;
    if (f == NULL || profile == NULL) {
        fprintf(stderr, "nfc: cannot write the profile %s\n", path);
        if (f != NULL)
            fclose(f);
        return 1;
    }
    fprintf(f, "# nfc instruction profile of %s: minstret on qemu-system-riscv32, RV32IMAC without Xpulp\n",
            net->name);
    fprintf(f, "# total is the whole nfc_run; per layer: layer, DMA copies, then each core's kernel share\n");
    fprintf(f, "total %llu\n", (unsigned long long)run_total);
    for (l = 0; l < profile_layers; l++) {
        const uint64_t *row = profile + (size_t)l * (1 + NFC_CORES);
        fprintf(f, "%u", (unsigned)l);
        for (c = 0; c <= NFC_CORES; c++)
            fprintf(f, " %llu", (unsigned long long)row[c]);
        fprintf(f, "\n");
    }
    return fclose(f) != 0;
}
