/* The schedule executor: walks a network's step table, waiting before each step for the
 * transfers the step's tokens name, so that transfers run while kernels compute. It is the same
 * for every backend; only the memory, DMA, fork and barrier primitives differ, and whether the
 * cores run at once (NFC_TEAM: one fork per layer, a barrier per kernel) or one after another. The table is checked
 * once, when the network is constructed (nfc_exec_check), so the walk itself only decodes a step
 * and issues it. */
#include "nfc_runtime.h"

#include <stdio.h>

const char *nfc_dump_dir = NULL;

/* No deferred transfer pending. */
#define NONE UINT32_MAX

/* Bytes a transfer spans on one side (64-bit: a corrupted table must not wrap). */
static uint64_t span(const nfc_dma *d, uint32_t stride)
{
    return d->chunks == 0 ? 0 : (uint64_t)(d->chunks - 1) * stride + d->chunk;
}

const char *nfc_space_name(uint32_t space)
{
    static const char *names[] = {"L1", "L2", "L3", "flash"};
    return space < NFC_CALLER ? names[space] : "a caller buffer";
}

/* The bytes the runtime has in `space`, or 0 for a space the network does not have. */
static uint32_t space_size(const nfc_network *net, const nfc_memory *mem, uint32_t space)
{
    if (space < NFC_CALLER)
        return mem->size[space];
    return space - NFC_CALLER < net->n_io ? net->io_bytes[space - NFC_CALLER] : 0;
}

static int bad_step(const nfc_network *net, uint32_t n, const char *what)
{
    char msg[256];
    snprintf(msg, sizeof msg, "step %u (layer '%s'): %s (corrupted step table)", (unsigned)n,
             net->steps[n].layer < net->n_layers ? net->layer_names[net->steps[n].layer] : "?",
             what);
    nfc_fail(msg);
    return 1;
}

/* Every transfer is checked against the sizes the runtime actually has, so a plan that does not
 * match the runtime (or a corrupted table) fails loudly instead of writing past a buffer. */
static int check_range(const nfc_network *net, uint32_t n, uint32_t space, uint32_t offset,
                       uint64_t bytes, uint32_t size)
{
    if (offset > size || bytes > (uint64_t)(size - offset)) {
        char msg[256];
        snprintf(msg, sizeof msg,
                 "step %u (layer '%s'): a transfer touches %s bytes %u..%llu, but %s is %u bytes "
                 "(the plan and the runtime disagree)",
                 (unsigned)n, net->layer_names[net->steps[n].layer], nfc_space_name(space),
                 (unsigned)offset, (unsigned long long)(offset + bytes), nfc_space_name(space),
                 (unsigned)size);
        nfc_fail(msg);
        return 1;
    }
    return 0;
}

/* A deferred transfer is one of a tail of transfers directly before a kernel of its layer,
 * which does not wait for it: otherwise the cores would start before their inputs are in L1.
 * (Its own tokens are those of the issue order, after the kernel's.) */
static int check_deferred(const nfc_network *net, uint32_t layer)
{
    uint32_t n, later = NONE;
    for (n = net->layer_start[layer]; n < net->layer_start[layer + 1]; n++) {
        const nfc_step *s = &net->steps[n];
        uint32_t m;
        if (s->kind == NFC_STEP_DMA) {
            if (s->deferred && later == NONE)
                later = n;
            else if (!s->deferred && later != NONE)
                return bad_step(net, n, "a transfer after a deferred one is not deferred");
            continue;
        }
        for (m = later; later != NONE && m < n; m++) {
            const nfc_step *d = &net->steps[m];
            if (m + 1 <= s->wait[d->u.dma.engine])
                return bad_step(net, n, "a kernel defers a transfer it waits for");
        }
        later = NONE;
    }
    if (later != NONE)
        return bad_step(net, later, "a deferred transfer with no kernel after it in its layer");
    return 0;
}

int nfc_exec_check(const nfc_network *net, const nfc_memory *mem)
{
    uint32_t layer, n;
    if (net->layer_start[0] != 0 || net->layer_start[net->n_layers] != net->n_steps)
        return bad_step(net, 0, "the layers do not cover the steps");
    for (layer = 0; layer < net->n_layers; layer++)
        if (net->layer_start[layer] > net->layer_start[layer + 1])
            return bad_step(net, net->layer_start[layer], "the layers' steps are out of order");
    for (n = 0; n < net->n_steps; n++) {
        const nfc_step *s = &net->steps[n];
        if (s->layer >= net->n_layers)
            return bad_step(net, n, "a step names a layer the network does not have");
        if (s->wait[NFC_CLUSTER_DMA] > n || s->wait[NFC_MICRO_DMA] > n)
            return bad_step(net, n, "a step waits for a transfer that is not before it");
        if (s->kind == NFC_STEP_KERNEL) {
            if (net->kernels[s->layer] == NULL)
                return bad_step(net, n, "a kernel step of a layer without a kernel");
        } else if (s->kind == NFC_STEP_DMA) {
            const nfc_dma *d = &s->u.dma;
            const uint32_t src_size = space_size(net, mem, d->src_space);
            const uint32_t dst_size = space_size(net, mem, d->dst_space);
            if (d->engine > NFC_MICRO_DMA)
                return bad_step(net, n, "a transfer on an engine the runtime does not have");
            /* the cluster DMA moves between L1 and the rest, the micro-DMA never touches L1: the
             * backends map each engine's transfers onto its hardware so */
            if (d->engine == NFC_CLUSTER_DMA && (d->src_space == NFC_L1) == (d->dst_space == NFC_L1))
                return bad_step(net, n, "a cluster-DMA transfer without L1 on exactly one side");
            if (d->engine == NFC_MICRO_DMA && (d->src_space == NFC_L1 || d->dst_space == NFC_L1))
                return bad_step(net, n, "a micro-DMA transfer that touches L1");
            if (check_range(net, n, d->src_space, d->src, span(d, d->src_stride), src_size) ||
                check_range(net, n, d->dst_space, d->dst, span(d, d->dst_stride), dst_size))
                return 1;
        } else {
            return bad_step(net, n, "a step of an unknown kind");
        }
        if (s->deferred > 1 || (s->deferred && s->kind != NFC_STEP_DMA))
            return bad_step(net, n, "a deferred flag that is not 0 or 1 on a transfer");
    }
    /* after the per-step checks: engines are in range */
    for (layer = 0; layer < net->n_layers; layer++)
        if (check_deferred(net, layer))
            return 1;
    return 0;
}

/* The base of `space`: one of the runtime's memories or a caller buffer. */
static uint8_t *space_base(nfc_memory *mem, uint8_t *const *io, uint32_t space)
{
    return space < NFC_CALLER ? mem->base[space] : io[space - NFC_CALLER];
}

/* One layer's steps as the executor walks them: runs of transfers, each but the last followed by
 * a kernel. Core 0 issues a run's transfers as it reaches them, except the kernel's deferred ones
 * (a tail of the run, for later tiles, which touch nothing the kernel does), waits for the
 * kernel's tokens, releases the cores, and then issues the deferred ones, each after its own
 * tokens, while the others compute. The compiler decides which are deferred and computes every
 * token for this order (compiler/src/plan/release.rs, checked by its race checker);
 * nfc_exec_check checks the flags. */
typedef struct {
    const nfc_network *net;
    nfc_memory *mem;
    uint8_t *const *io;
    /* the layer's steps [start, end) */
    uint32_t start, end;
    /* team walk: the layer's first kernel, and the first of its deferred transfers (or NONE) */
    uint32_t kernel, later;
} walk;

/* Waits for step s's tokens. */
static void wait_tokens(const nfc_step *s)
{
    if (s->wait[NFC_CLUSTER_DMA] != 0)
        nfc_dma_wait(NFC_CLUSTER_DMA, s->wait[NFC_CLUSTER_DMA]);
    if (s->wait[NFC_MICRO_DMA] != 0)
        nfc_dma_wait(NFC_MICRO_DMA, s->wait[NFC_MICRO_DMA]);
}

/* Issues transfer n after its tokens (core 0 only); inline, as the walk's one hot path. */
static inline void issue(const walk *w, uint32_t n)
{
    const nfc_step *s = &w->net->steps[n];
    const nfc_dma *d = &s->u.dma;
    wait_tokens(s);
    nfc_dma_start(d, space_base(w->mem, w->io, d->dst_space) + d->dst,
                  space_base(w->mem, w->io, d->src_space) + d->src, n + 1);
}

/* Issues the deferred transfers [a, b), each after its own tokens. */
static void issue_deferred(const walk *w, uint32_t a, uint32_t b)
{
    for (; a < b; a++)
        issue(w, a);
}

#ifdef NFC_TEAM
/* Runs kernel step k's share of the calling core. */
static void run_kernel(const walk *w, const nfc_step *k)
{
    nfc_call call;
    call.tile = &k->u.tile;
    call.l1 = w->mem->base[NFC_L1];
    call.layer = k->layer;
    w->net->kernels[k->layer](&call);
}

/* The cores run at once (the GAP8 backends, and the host's threads): one fork per layer, in
 * which every core walks the layer's steps from its first kernel, each kernel ending at a
 * barrier, and a kernel before which core 0 issued or waits for anything beginning at another.
 * Every core reads the same table, so nothing but the barriers is shared. */
static void team_walk(void *arg)
{
    const walk *w = (const walk *)arg;
    const nfc_step *steps = w->net->steps;
    const int master = nfc_core_id() == 0;
    uint32_t n, later = w->later;
    int issued = 0;
    for (n = w->kernel; n < w->end; n++) {
        const nfc_step *s = &steps[n];
        if (s->kind == NFC_STEP_DMA) {
            if (s->deferred) {
                if (later == NONE)
                    later = n;
            } else {
                issued = 1;
                if (master)
                    issue(w, n);
            }
            continue;
        }
        /* the first kernel was released by the fork */
        if (n != w->kernel && (issued || s->wait[NFC_CLUSTER_DMA] != 0 || s->wait[NFC_MICRO_DMA] != 0)) {
            if (master)
                wait_tokens(s);
            nfc_barrier();
        }
        if (master && later != NONE)
            issue_deferred(w, later, n);
        later = NONE;
        issued = 0;
        run_kernel(w, s);
        nfc_barrier();
    }
}

static void walk_layer(walk *w)
{
    const nfc_step *steps = w->net->steps;
    uint32_t n;
    w->later = NONE;
    for (n = w->start; n < w->end; n++) {
        if (steps[n].kind == NFC_STEP_KERNEL) {
            w->kernel = n;
            wait_tokens(&steps[n]);
            nfc_fork(team_walk, w);
            return;
        }
        if (!steps[n].deferred)
            issue(w, n);
        else if (w->later == NONE)
            w->later = n;
    }
}
#else
/* The cores run one after another (host, rv32): the same order of issues and waits, with one
 * fork per kernel. */
static void walk_layer(walk *w)
{
    const nfc_step *steps = w->net->steps;
    uint32_t n, later = NONE;
    nfc_call call;
    call.l1 = w->mem->base[NFC_L1];
    for (n = w->start; n < w->end; n++) {
        const nfc_step *s = &steps[n];
        if (s->kind == NFC_STEP_DMA) {
            if (!s->deferred)
                issue(w, n);
            else if (later == NONE)
                later = n;
            continue;
        }
        wait_tokens(s);
        if (later != NONE)
            issue_deferred(w, later, n);
        later = NONE;
        call.tile = &s->u.tile;
        call.layer = s->layer;
        nfc_fork(w->net->kernels[s->layer], &call);
    }
}
#endif

int nfc_exec(const nfc_network *net, nfc_memory *mem, uint8_t *const *io)
{
    uint32_t layer;
    walk w;
    w.net = net;
    w.mem = mem;
    w.io = io;
    for (layer = 0; layer < net->n_layers; layer++) {
        w.start = net->layer_start[layer];
        w.end = net->layer_start[layer + 1];
        walk_layer(&w);
        /* no wait here: the next layer's steps wait for what they need, so this layer's last
         * stores overlap the next layer's start; a dump reads the layer's outputs, so it waits */
        if (nfc_dump_dir != NULL)
            nfc_dma_wait_all();
        if (nfc_layer_done(net, mem, layer) != 0)
            return (int)layer + 1;
    }
    /* the outputs are complete when the inference returns */
    nfc_dma_wait_all();
    return 0;
}
