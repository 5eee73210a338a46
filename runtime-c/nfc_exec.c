/* The schedule executor: walks a network's step table in order, waiting before each step for
 * the transfers the step's tokens name, so that transfers run while kernels compute. It is the
 * same for every backend; only the memory, DMA and fork primitives differ. The table is checked
 * once, when the network is constructed (nfc_exec_check), so the walk itself only decodes a step
 * and issues it. */
#include "nfc_runtime.h"

#include <stdio.h>

const char *nfc_dump_dir = NULL;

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
    }
    return 0;
}

/* The base of `space`: one of the runtime's memories or a caller buffer. */
static uint8_t *space_base(nfc_memory *mem, uint8_t *const *io, uint32_t space)
{
    return space < NFC_CALLER ? mem->base[space] : io[space - NFC_CALLER];
}

int nfc_exec(const nfc_network *net, nfc_memory *mem, uint8_t *const *io)
{
    uint32_t layer, n;
    nfc_call call;
    call.l1 = mem->base[NFC_L1];
    for (layer = 0; layer < net->n_layers; layer++) {
        for (n = net->layer_start[layer]; n < net->layer_start[layer + 1]; n++) {
            const nfc_step *s = &net->steps[n];
            /* the transfers this step depends on (the schedule's tokens, checked race-free) */
            if (s->wait[NFC_CLUSTER_DMA] != 0)
                nfc_dma_wait(NFC_CLUSTER_DMA, s->wait[NFC_CLUSTER_DMA]);
            if (s->wait[NFC_MICRO_DMA] != 0)
                nfc_dma_wait(NFC_MICRO_DMA, s->wait[NFC_MICRO_DMA]);
            if (s->kind == NFC_STEP_DMA) {
                const nfc_dma *d = &s->u.dma;
                nfc_dma_start(d, space_base(mem, io, d->dst_space) + d->dst,
                              space_base(mem, io, d->src_space) + d->src, n + 1);
            } else {
                call.tile = &s->u.tile;
                call.layer = s->layer;
                nfc_fork(net->kernels[s->layer], &call);
            }
        }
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
