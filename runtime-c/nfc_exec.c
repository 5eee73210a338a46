/* The schedule executor: walks a network's step table in order, waiting before each step for
 * the transfers the step's tokens name, so that transfers run while kernels compute. It is the
 * same for every backend; only the memory, DMA and fork primitives differ. */
#include "nfc_runtime.h"

#include <stdio.h>

const char *nfc_dump_dir = NULL;

/* Bytes a transfer spans on one side. */
static uint32_t span(const nfc_dma *d, uint32_t stride)
{
    return d->chunks == 0 ? 0 : (d->chunks - 1) * stride + d->chunk;
}

static uint8_t *space_base(nfc_memory *mem, uint8_t *const *io, uint32_t space, uint32_t *size,
                           const nfc_network *net)
{
    if (space < NFC_CALLER) {
        *size = mem->size[space];
        return mem->base[space];
    }
    *size = net->io_bytes[space - NFC_CALLER];
    return io[space - NFC_CALLER];
}

const char *nfc_space_name(uint32_t space)
{
    static const char *names[] = {"L1", "L2", "L3", "flash"};
    return space < NFC_CALLER ? names[space] : "a caller buffer";
}

/* Every transfer is checked against the sizes the runtime actually has, so a plan that does not
 * match the runtime (or a corrupted table) fails loudly instead of writing past a buffer. */
static int check_range(const nfc_network *net, uint32_t n, uint32_t space, uint32_t offset,
                       uint32_t bytes, uint32_t size)
{
    if (offset > size || bytes > size - offset) {
        char msg[256];
        snprintf(msg, sizeof msg,
                 "step %u (layer '%s'): a transfer touches %s bytes %u..%u, but %s is %u bytes "
                 "(the plan and the runtime disagree)",
                 (unsigned)n, net->layer_names[net->steps[n].layer], nfc_space_name(space),
                 (unsigned)offset, (unsigned)(offset + bytes), nfc_space_name(space), (unsigned)size);
        nfc_fail(msg);
        return 1;
    }
    return 0;
}

int nfc_exec(const nfc_network *net, nfc_memory *mem, uint8_t *const *io)
{
    uint32_t layer, n;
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
                uint32_t src_size, dst_size;
                uint8_t *src = space_base(mem, io, d->src_space, &src_size, net);
                uint8_t *dst = space_base(mem, io, d->dst_space, &dst_size, net);
                if (check_range(net, n, d->src_space, d->src, span(d, d->src_stride), src_size) ||
                    check_range(net, n, d->dst_space, d->dst, span(d, d->dst_stride), dst_size))
                    return (int)layer + 1;
                nfc_dma_start(d, dst + d->dst, src + d->src, n + 1);
            } else {
                nfc_call call;
                call.tile = &s->u.tile;
                call.l1 = mem->base[NFC_L1];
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
