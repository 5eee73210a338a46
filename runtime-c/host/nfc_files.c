/* The file side of the backends that have a file system: the host, and rv32 through
 * semihosting. Reading the weight image and writing layer dumps with stdio. */
#include "../nfc_runtime.h"

#include <stdio.h>

int nfc_load_image(nfc_memory *mem, const nfc_network *net, const char *path)
{
    FILE *f = fopen(path, "rb");
    size_t got;
    int extra;
    if (f == NULL) {
        fprintf(stderr, "nfc: cannot open the weight image %s\n", path);
        return 1;
    }
    got = fread(mem->base[NFC_FLASH], 1, net->flash_bytes, f);
    extra = fgetc(f);
    fclose(f);
    if (got != net->flash_bytes || extra != EOF) {
        fprintf(stderr, "nfc: %s is not this network's weight image (%u bytes expected)\n", path,
                (unsigned)net->flash_bytes);
        return 1;
    }
    return 0;
}

void nfc_dump_layer(const nfc_network *net, const nfc_memory *mem, uint32_t layer)
{
    uint32_t i;
    if (nfc_dump_dir == NULL)
        return;
    for (i = 0; i < net->n_dumps; i++) {
        const nfc_dump *d = &net->dumps[i];
        char path[1024];
        FILE *f;
        /* caller buffers are the outputs, written by the caller */
        if (d->layer != layer || d->space >= NFC_CALLER)
            continue;
        snprintf(path, sizeof path, "%s/%u.bin", nfc_dump_dir, (unsigned)d->tensor);
        f = fopen(path, "wb");
        if (f == NULL || fwrite(mem->base[d->space] + d->offset, 1, d->bytes, f) != d->bytes) {
            char msg[1100];
            snprintf(msg, sizeof msg, "cannot write %s (network %s)", path, net->name);
            if (f != NULL)
                fclose(f);
            nfc_fail(msg);
            return;
        }
        fclose(f);
    }
}
