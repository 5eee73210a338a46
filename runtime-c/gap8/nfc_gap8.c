/* GAP8 backend (PMSIS): the schedule runs on the cluster's master core, each layer's walk is
 * forked to the 8 cores once (NFC_TEAM: its kernels separated by team barriers), the cluster
 * DMA moves L2 <-> L1 and the micro-DMA moves HyperRAM <-> L2. The weight image is copied from
 * the read-only filesystem into HyperRAM once, at construct time; flash offsets of the schedule
 * are offsets into that copy.
 *
 * The application opens the HyperRAM and filesystem devices and hands them over with
 * nfc_gap8_set_devices() before constructing the network. */
#include "pmsis.h"
/* the BSP is not part of pmsis.h: the HyperRAM driver (pi_ram_*, pi_cl_ram_*) and the
 * filesystem (pi_fs_*) have their own headers, as in the SDK's fs_to_l3_copy example */
#include "bsp/fs.h"
#include "bsp/ram.h"

#include "../nfc_runtime.h"

#ifndef NFC_TEAM
#error "the GAP8 backend's cores run at once: build with -DNFC_TEAM (gap8.mk does)"
#endif

/* Requests in flight per engine (NFC_DMA_QUEUE). The cluster DMA (mchan) gives each command one
 * of its hardware transfer counters, and pushing a command when none is free stalls the issuing
 * core until one is; the micro-DMA queues HyperRAM requests in software. nfc keeps at most this
 * many per engine and, when an engine's ring is full, waits for its oldest request first: an
 * extra wait is always legal, it only costs overlap. */
#define MAX_PENDING NFC_DMA_QUEUE

/* The cluster's stacks, set in the task: left unset, pulp-os gives 2 KB to core 0 and 1 KB to
 * the others and nothing checks them. gap8.mk gives nfc's figures (target::CLUSTER_STACKS, in
 * the build's report.txt), which cover the deepest call chain of the GAP8 form with a margin. */
#if !defined(NFC_GAP8_STACK) || !defined(NFC_GAP8_SLAVE_STACK)
#error "build with gap8.mk: it gives the cluster's stacks (-DNFC_GAP8_STACK, -DNFC_GAP8_SLAVE_STACK)"
#endif

/* HyperRAM transfers whose size is not a multiple of 4 take the driver's slow misaligned path:
 * the weight copy starts on a 4-byte boundary and moves whole words */
#define ROUND4(n) (((n) + 3u) & ~3u)

static struct pi_device *ram_dev, *fs_dev;
static struct pi_device cluster_dev;
static uint32_t l3_base, flash_base;

/* one ring per engine: the requests in issue order with their tokens */
static pi_cl_dma_cmd_t dma_cmds[MAX_PENDING];
static pi_cl_ram_req_t ram_reqs[MAX_PENDING];
static uint32_t tokens[2][MAX_PENDING];
static uint32_t head[2], tail[2];

/** Hands the runtime the application's open HyperRAM and filesystem devices. */
void nfc_gap8_set_devices(struct pi_device *ram, struct pi_device *fs);

void nfc_gap8_set_devices(struct pi_device *ram, struct pi_device *fs)
{
    ram_dev = ram;
    fs_dev = fs;
}

int nfc_memory_init(nfc_memory *mem, const nfc_network *net)
{
    struct pi_cluster_conf conf;
    int s;
    for (s = 0; s < NFC_CALLER; s++) {
        mem->base[s] = NULL;
        mem->size[s] = 0;
    }
    /* nfc_cycles() on the fabric controller reads its counter, which runs only once started */
    pi_perf_conf(1 << PI_PERF_CYCLES);
    pi_perf_reset();
    pi_perf_start();
    pi_cluster_conf_init(&conf);
    pi_open_from_conf(&cluster_dev, &conf);
    if (pi_cluster_open(&cluster_dev) != 0)
        return 1;
    mem->size[NFC_L1] = net->l1_bytes;
    mem->size[NFC_L2] = net->l2_bytes;
    mem->size[NFC_L3] = net->l3_bytes;
    mem->size[NFC_FLASH] = net->flash_bytes;
    mem->base[NFC_L1] = (uint8_t *)pi_cl_l1_malloc(&cluster_dev, net->l1_bytes);
    mem->base[NFC_L2] = (uint8_t *)pi_l2_malloc(net->l2_bytes);
    if (mem->base[NFC_L1] == NULL || mem->base[NFC_L2] == NULL || ram_dev == NULL)
        return 1;
    /* L3 and the weight copy are HyperRAM addresses, not CPU pointers */
    if (pi_ram_alloc(ram_dev, &l3_base, ROUND4(net->l3_bytes) + ROUND4(net->flash_bytes)) != 0)
        return 1;
    flash_base = l3_base + ROUND4(net->l3_bytes);
    mem->base[NFC_L3] = (uint8_t *)(uintptr_t)l3_base;
    mem->base[NFC_FLASH] = (uint8_t *)(uintptr_t)flash_base;
    return 0;
}

void nfc_memory_free(nfc_memory *mem)
{
    if (mem->base[NFC_L1] != NULL)
        pi_cl_l1_free(&cluster_dev, mem->base[NFC_L1], mem->size[NFC_L1]);
    if (mem->base[NFC_L2] != NULL)
        pi_l2_free(mem->base[NFC_L2], mem->size[NFC_L2]);
    if (ram_dev != NULL && mem->base[NFC_L3] != NULL)
        pi_ram_free(ram_dev, l3_base, ROUND4(mem->size[NFC_L3]) + ROUND4(mem->size[NFC_FLASH]));
    pi_cluster_close(&cluster_dev);
}

int nfc_load_image(nfc_memory *mem, const nfc_network *net, const char *path)
{
    /* through the L2 staging area, which is free before the first inference, in whole words */
    uint8_t *buf = mem->base[NFC_L2];
    const uint32_t chunk = mem->size[NFC_L2] & ~3u;
    uint32_t done = 0;
    uint8_t extra;
    pi_fs_file_t *file;
    if (fs_dev == NULL || chunk == 0) {
        printf("nfc runtime: no filesystem device or no L2 to stage the image through\n");
        return 1;
    }
    file = pi_fs_open(fs_dev, path, 0);
    if (file == NULL) {
        printf("nfc runtime: %s is not on the read-only filesystem\n", path);
        return 1;
    }
    while (done < net->flash_bytes) {
        uint32_t n = net->flash_bytes - done < chunk ? net->flash_bytes - done : chunk;
        if ((uint32_t)pi_fs_read(file, buf, n) != n) {
            printf("nfc runtime: %s ends after %u bytes; the plan's image has %u: flash the build's own image\n",
                   path, (unsigned)done, (unsigned)net->flash_bytes);
            pi_fs_close(file);
            return 1;
        }
        /* the last chunk padded to a word: the bytes past the image are never read */
        pi_ram_write(ram_dev, flash_base + done, buf, ROUND4(n));
        done += n;
    }
    /* a longer file is another build's image */
    if (pi_fs_read(file, &extra, 1) != 0) {
        printf("nfc runtime: %s is longer than the plan's image of %u bytes: flash the build's own image\n",
               path, (unsigned)net->flash_bytes);
        pi_fs_close(file);
        return 1;
    }
    pi_fs_close(file);
    return 0;
}

/* Waits for the oldest request of `engine` and drops it from its ring. */
static void wait_oldest(uint32_t engine)
{
    const uint32_t i = head[engine] % MAX_PENDING;
    if (engine == NFC_MICRO_DMA)
        pi_cl_ram_copy_wait(&ram_reqs[i]);
    else
        pi_cl_dma_cmd_wait(&dma_cmds[i]);
    head[engine]++;
}

void nfc_dma_wait(uint32_t engine, uint32_t token)
{
    while (head[engine] != tail[engine] && tokens[engine][head[engine] % MAX_PENDING] <= token)
        wait_oldest(engine);
}

void nfc_dma_wait_all(void)
{
    nfc_dma_wait(NFC_CLUSTER_DMA, UINT32_MAX);
    nfc_dma_wait(NFC_MICRO_DMA, UINT32_MAX);
}

void nfc_dma_start(const nfc_dma *d, uint8_t *dst, const uint8_t *src, uint32_t token)
{
    const uint32_t size = d->chunks * d->chunk;
    const uint32_t e = d->engine == NFC_MICRO_DMA ? NFC_MICRO_DMA : NFC_CLUSTER_DMA;
    uint32_t slot;
    if (tail[e] - head[e] == MAX_PENDING)
        wait_oldest(e);
    slot = tail[e] % MAX_PENDING;
    tokens[e][slot] = token;
    tail[e]++;
    if (e == NFC_MICRO_DMA) {
        /* HyperRAM (L3 or the weight copy) on one side, L2 on the other */
        const int ext2loc = d->src_space == NFC_L3 || d->src_space == NFC_FLASH;
        const uint32_t ram = (uint32_t)(uintptr_t)(ext2loc ? src : dst);
        uint8_t *l2 = ext2loc ? dst : (uint8_t *)(uintptr_t)src;
        const uint32_t stride = ext2loc ? d->src_stride : d->dst_stride;
        if (d->chunks == 1)
            pi_cl_ram_copy(ram_dev, ram, l2, size, ext2loc, &ram_reqs[slot]);
        else
            pi_cl_ram_copy_2d(ram_dev, ram, l2, size, stride, d->chunk, ext2loc, &ram_reqs[slot]);
    } else {
        /* L2 (or a caller buffer in L2) is the external side, L1 the local one */
        const int ext2loc = d->dst_space == NFC_L1;
        const uint32_t ext = (uint32_t)(uintptr_t)(ext2loc ? src : dst);
        const uint32_t loc = (uint32_t)(uintptr_t)(ext2loc ? dst : src);
        const uint32_t stride = ext2loc ? d->src_stride : d->dst_stride;
        const pi_cl_dma_dir_e dir = ext2loc ? PI_CL_DMA_DIR_EXT2LOC : PI_CL_DMA_DIR_LOC2EXT;
        if (d->chunks == 1)
            pi_cl_dma_cmd(ext, loc, size, dir, &dma_cmds[slot]);
        else
            pi_cl_dma_cmd_2d(ext, loc, size, stride, d->chunk, dir, &dma_cmds[slot]);
    }
}

void nfc_fork(void (*fn)(void *), void *arg) { pi_cl_team_fork(NFC_CORES, fn, arg); }

void nfc_barrier(void) { pi_cl_team_barrier(); }

int nfc_core_id(void) { return (int)pi_core_id(); }

uint32_t nfc_cycles(void) { return (uint32_t)pi_perf_read(PI_PERF_CYCLES); }

void nfc_fail(const char *what) { printf("nfc runtime: %s\n", what); }

/* the performance counter at the end of each layer of the last inference (the first
 * NFC_GAP8_PROFILED layers), for nfc_gap8_print_layer_cycles */
#define NFC_GAP8_PROFILED 1024
static uint32_t layer_end[NFC_GAP8_PROFILED], run_start;
static const nfc_network *profiled;

int nfc_layer_done(const nfc_network *net, const nfc_memory *mem, uint32_t layer)
{
    (void)mem;
    profiled = net;
    if (layer < NFC_GAP8_PROFILED)
        layer_end[layer] = nfc_cycles();
    return 0;
}

/* Prints the cluster cycles each layer of the last inference took (from the cluster's start;
 * a layer without steps of its own, an aliasing one, shows 0). */
void nfc_gap8_print_layer_cycles(void)
{
    uint32_t l, previous = run_start;
    if (profiled == NULL)
        return;
    for (l = 0; l < profiled->n_layers && l < NFC_GAP8_PROFILED; l++) {
        printf("  layer %3u %-24s %10u cycles\n", (unsigned)l, profiled->layer_names[l],
               (unsigned)(layer_end[l] - previous));
        previous = layer_end[l];
    }
}

typedef struct {
    const nfc_network *net;
    nfc_memory *mem;
    uint8_t *const *io;
    int rc;
} run_args;

static void cluster_entry(void *arg)
{
    run_args *a = (run_args *)arg;
    pi_perf_conf(1 << PI_PERF_CYCLES);
    pi_perf_start();
    run_start = nfc_cycles();
    a->rc = nfc_exec(a->net, a->mem, a->io);
}

int nfc_run(const nfc_network *net, nfc_memory *mem, uint8_t *const *io)
{
    struct pi_cluster_task task;
    run_args a;
    a.net = net;
    a.mem = mem;
    a.io = io;
    a.rc = 0;
    pi_cluster_task(&task, cluster_entry, &a);
    task.stack_size = NFC_GAP8_STACK;
    task.slave_stack_size = NFC_GAP8_SLAVE_STACK;
    /* -1 when the stacks cannot be allocated: then the task never ran */
    if (pi_cluster_send_task_to_cl(&cluster_dev, &task) != 0) {
        printf("nfc runtime: the cluster task did not start (stacks of %u + %u x %u bytes in L1?)\n",
               (unsigned)NFC_GAP8_STACK, (unsigned)(NFC_CORES - 1), (unsigned)NFC_GAP8_SLAVE_STACK);
        return 1;
    }
    return a.rc;
}

int nfc_profile_write(const nfc_network *net, const char *path)
{
    printf("nfc: the GAP8 backend does not write instruction profiles (%s, %s)\n", net->name, path);
    return 1;
}
