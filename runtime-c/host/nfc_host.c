/* Host backend: runs the generated network on a PC, as a model of GAP8's memories.
 *
 * L1 and L2 are allocated at exactly the planned sizes (NFC_HOST_L1_BYTES / NFC_HOST_L2_BYTES
 * override them, to test that a mismatch is caught), each between two runs of guard bytes that are
 * checked after every layer. DMA is memcpy (or, built with -DNFC_ASYNC_CHECK, an adversarial
 * asynchronous DMA that turns every missing wait into wrong output); the 8 cluster cores run one
 * after another, or, built with -DNFC_HOST_THREADS -DNFC_TEAM, as 8 threads at once. */
#define _POSIX_C_SOURCE 200112L /* clock_gettime, pthread barriers */
#include "../nfc_runtime.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#ifdef NFC_HOST_THREADS
#include <pthread.h>
#endif

#define GUARD_BYTES 64
#define GUARD_VALUE 0xA5

#ifndef NFC_HOST_THREADS
static int current_core;
#endif

static uint8_t *guarded_alloc(uint32_t bytes)
{
    uint8_t *p = (uint8_t *)malloc((size_t)bytes + 2 * GUARD_BYTES);
    if (p == NULL)
        return NULL;
    memset(p, GUARD_VALUE, GUARD_BYTES);
    memset(p + GUARD_BYTES, 0, bytes);
    memset(p + GUARD_BYTES + bytes, GUARD_VALUE, GUARD_BYTES);
    return p + GUARD_BYTES;
}

static void guarded_free(uint8_t *p)
{
    if (p != NULL)
        free(p - GUARD_BYTES);
}

static int guards_intact(const uint8_t *p, uint32_t bytes)
{
    int i;
    for (i = 0; i < GUARD_BYTES; i++)
        if (p[-1 - i] != GUARD_VALUE || p[bytes + (uint32_t)i] != GUARD_VALUE)
            return 0;
    return 1;
}

int nfc_memory_init(nfc_memory *mem, const nfc_network *net)
{
    int s;
    memset(mem, 0, sizeof *mem);
#ifdef NFC_HOST_L1_BYTES
    mem->size[NFC_L1] = NFC_HOST_L1_BYTES;
#else
    mem->size[NFC_L1] = net->l1_bytes;
#endif
#ifdef NFC_HOST_L2_BYTES
    mem->size[NFC_L2] = NFC_HOST_L2_BYTES;
#else
    mem->size[NFC_L2] = net->l2_bytes;
#endif
    mem->size[NFC_L3] = net->l3_bytes;
    mem->size[NFC_FLASH] = net->flash_bytes;
    for (s = 0; s < NFC_CALLER; s++) {
        mem->base[s] = guarded_alloc(mem->size[s]);
        if (mem->base[s] == NULL) {
            nfc_memory_free(mem);
            return 1;
        }
    }
    return 0;
}

void nfc_memory_free(nfc_memory *mem)
{
    int s;
    for (s = 0; s < NFC_CALLER; s++) {
        guarded_free(mem->base[s]);
        mem->base[s] = NULL;
    }
}

static void copy(const nfc_dma *d, uint8_t *dst, const uint8_t *src)
{
    uint32_t i;
    for (i = 0; i < d->chunks; i++)
        memcpy(dst + (size_t)i * d->dst_stride, src + (size_t)i * d->src_stride, d->chunk);
}

#ifndef NFC_ASYNC_CHECK

/* memcpy DMA: every transfer is complete when it starts, so waits have nothing to do */
void nfc_dma_start(const nfc_dma *d, uint8_t *dst, const uint8_t *src, uint32_t token)
{
    (void)token;
    copy(d, dst, src);
}

void nfc_dma_wait(uint32_t engine, uint32_t token)
{
    (void)engine;
    (void)token;
}

void nfc_dma_wait_all(void) {}

#else

/* Adversarial DMA (make host-async): each engine works through its queue in order, as GAP8's do.
 * A transfer fills its destination with POISON when it begins (when it reaches the head of its
 * engine's queue) and copies only when a step waits for it (or for a later transfer on its
 * engine), at the end of the inference, or when its engine's queue is full. So a kernel that
 * reads a buffer before waiting for the transfer that fills it reads poison, and a transfer whose
 * source is overwritten before anyone waited for it copies the wrong bytes: a missing wait gives
 * wrong output. */
#define POISON 0x5B
#define QUEUE 4096

typedef struct {
    nfc_dma d;
    uint8_t *dst;
    const uint8_t *src;
    uint32_t token;
} pending;

static pending queue[2][QUEUE];
static uint32_t head[2], tail[2];

static void begin(const pending *p)
{
    uint32_t i;
    for (i = 0; i < p->d.chunks; i++)
        memset(p->dst + (size_t)i * p->d.dst_stride, POISON, p->d.chunk);
}

static void complete_until(uint32_t engine, uint32_t token)
{
    while (head[engine] != tail[engine] && queue[engine][head[engine] % QUEUE].token <= token) {
        const pending *p = &queue[engine][head[engine] % QUEUE];
        copy(&p->d, p->dst, p->src);
        head[engine]++;
        if (head[engine] != tail[engine])
            begin(&queue[engine][head[engine] % QUEUE]);
    }
}

void nfc_dma_start(const nfc_dma *d, uint8_t *dst, const uint8_t *src, uint32_t token)
{
    uint32_t e = d->engine;
    pending *p;
    if (tail[e] - head[e] == QUEUE)
        complete_until(e, queue[e][head[e] % QUEUE].token);
    p = &queue[e][tail[e] % QUEUE];
    p->d = *d;
    p->dst = dst;
    p->src = src;
    p->token = token;
    tail[e]++;
    if (tail[e] - head[e] == 1)
        begin(p);
}

void nfc_dma_wait(uint32_t engine, uint32_t token) { complete_until(engine, token); }

void nfc_dma_wait_all(void)
{
    complete_until(NFC_CLUSTER_DMA, UINT32_MAX);
    complete_until(NFC_MICRO_DMA, UINT32_MAX);
}

#endif

#ifdef NFC_HOST_THREADS

/* The 8 cores as threads (make host-threads, which builds with NFC_TEAM): a fork runs fn on the
 * caller as core 0 and on 7 threads beside it, and joins them; nfc_barrier is a pthread barrier.
 * So the executor's team walk runs here as on GAP8, and ThreadSanitizer (EXTRA_CFLAGS=
 * -fsanitize=thread) sees a kernel and a copy that touch the same bytes without a barrier or
 * wait between them. */
static pthread_barrier_t team_barrier;
static pthread_key_t core_key;
static int team_ready;
static const int core_index[NFC_CORES] = {0, 1, 2, 3, 4, 5, 6, 7};
static void (*team_fn)(void *);
static void *team_arg;

static void *core_main(void *core)
{
    pthread_setspecific(core_key, core);
    team_fn(team_arg);
    return NULL;
}

void nfc_fork(void (*fn)(void *), void *arg)
{
    pthread_t threads[NFC_CORES];
    int c;
    if (!team_ready) {
        if (pthread_key_create(&core_key, NULL) != 0 ||
            pthread_barrier_init(&team_barrier, NULL, NFC_CORES) != 0)
            nfc_fail("cannot set up the cluster's threads");
        team_ready = 1;
    }
    team_fn = fn;
    team_arg = arg;
    for (c = 1; c < NFC_CORES; c++)
        if (pthread_create(&threads[c], NULL, core_main, (void *)&core_index[c]) != 0)
            nfc_fail("cannot start a cluster core's thread");
    pthread_setspecific(core_key, &core_index[0]);
    fn(arg);
    for (c = 1; c < NFC_CORES; c++)
        pthread_join(threads[c], NULL);
}

int nfc_core_id(void)
{
    const int *core = (const int *)pthread_getspecific(core_key);
    return core != NULL ? *core : 0;
}

void nfc_barrier(void) { pthread_barrier_wait(&team_barrier); }

#ifdef __SANITIZE_THREAD__
/* Under ThreadSanitizer (-fsanitize=thread), the first race ends the program with a failing
 * status (its default only prints the report and exits 0). */
const char *__tsan_default_options(void);
const char *__tsan_default_options(void) { return "halt_on_error=1"; }
#endif

#else

void nfc_fork(void (*fn)(void *), void *arg)
{
    for (current_core = 0; current_core < NFC_CORES; current_core++)
        fn(arg);
    current_core = 0;
}

int nfc_core_id(void) { return current_core; }

#endif

uint32_t nfc_cycles(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)((uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec);
}

void nfc_fail(const char *what)
{
    fprintf(stderr, "nfc runtime: %s\n", what);
    exit(3);
}

int nfc_layer_done(const nfc_network *net, const nfc_memory *mem, uint32_t layer)
{
    int s;
    for (s = 0; s < NFC_CALLER; s++) {
        if (!guards_intact(mem->base[s], mem->size[s])) {
            char msg[256];
            snprintf(msg, sizeof msg,
                     "the guard bytes around %s (%u bytes) were overwritten during layer %u '%s'",
                     nfc_space_name((uint32_t)s), (unsigned)mem->size[s], (unsigned)layer, net->layer_names[layer]);
            nfc_fail(msg);
            return 1;
        }
    }
    nfc_dump_layer(net, mem, layer);
    return 0;
}

int nfc_run(const nfc_network *net, nfc_memory *mem, uint8_t *const *io)
{
    return nfc_exec(net, mem, io);
}

int nfc_profile_write(const nfc_network *net, const char *path)
{
    fprintf(stderr, "nfc: the host backend does not count instructions (%s not written); "
                    "use the rv32 build (make rv32) for a profile of %s\n",
            path, net->name);
    return 1;
}
