/* File helpers of the host program (see nfc_io.h). Malformed files give an error, never a crash. */
#include "nfc_io.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint32_t count(const uint32_t *shape, int rank)
{
    uint32_t n = 1;
    int i;
    for (i = 0; i < rank; i++)
        n *= shape[i];
    return n;
}

/* Reads a whole (small) file; NULL if missing or too large. */
static unsigned char *slurp(const char *path, size_t limit, size_t *len)
{
    FILE *f = fopen(path, "rb");
    unsigned char *buf;
    if (f == NULL)
        return NULL;
    buf = (unsigned char *)malloc(limit + 1);
    if (buf == NULL) {
        fclose(f);
        return NULL;
    }
    *len = fread(buf, 1, limit + 1, f);
    fclose(f);
    if (*len > limit) {
        free(buf);
        return NULL;
    }
    return buf;
}

static int read_npy(const char *path, const unsigned char *b, size_t len, const uint32_t *shape,
                    int rank, float *out)
{
    size_t header, n = count(shape, rank);
    char want[128], text[512];
    char dims[96] = "";
    int i;
    if (len < 10 || memcmp(b, "\x93NUMPY", 6) != 0 || b[6] != 1) {
        fprintf(stderr, "%s: not a version 1.0 .npy file\n", path);
        return 1;
    }
    header = (size_t)b[8] | ((size_t)b[9] << 8);
    if (10 + header > len || header >= sizeof text) {
        fprintf(stderr, "%s: malformed .npy header\n", path);
        return 1;
    }
    memcpy(text, b + 10, header);
    text[header] = 0;
    if (strstr(text, "'<f4'") == NULL || strstr(text, "'fortran_order': False") == NULL) {
        fprintf(stderr, "%s: the host program reads little-endian float32 C-order .npy only\n",
                path);
        return 1;
    }
    for (i = 0; i < rank; i++) {
        char d[16];
        snprintf(d, sizeof d, i + 1 < rank ? "%u, " : (rank == 1 ? "%u," : "%u"), (unsigned)shape[i]);
        strncat(dims, d, sizeof dims - strlen(dims) - 1);
    }
    snprintf(want, sizeof want, "'shape': (%s)", dims);
    if (strstr(text, want) == NULL || len - 10 - header != n * 4) {
        fprintf(stderr, "%s: the tensor does not have the input's shape (%s)\n", path, dims);
        return 1;
    }
    memcpy(out, b + 10 + header, n * 4);
    return 0;
}

static int read_pgm(const char *path, const unsigned char *b, size_t len, const uint32_t *shape,
                    int rank, float mean, float scale, float *out)
{
    unsigned w = 0, h = 0, maxval = 0;
    size_t at = 2, i;
    int field, got;
    unsigned *vals[3];
    vals[0] = &w;
    vals[1] = &h;
    vals[2] = &maxval;
    if (len < 2 || b[0] != 'P' || b[1] != '5') {
        fprintf(stderr, "%s: not a binary (P5) PGM image\n", path);
        return 1;
    }
    for (field = 0; field < 3; field++) {
        got = 0;
        while (at < len && (b[at] == ' ' || b[at] == '\t' || b[at] == '\n' || b[at] == '\r' || b[at] == '#')) {
            if (b[at] == '#')
                while (at < len && b[at] != '\n')
                    at++;
            else
                at++;
        }
        while (at < len && b[at] >= '0' && b[at] <= '9' && *vals[field] < 100000) {
            *vals[field] = *vals[field] * 10 + (unsigned)(b[at++] - '0');
            got = 1;
        }
        if (!got) {
            fprintf(stderr, "%s: malformed PGM header\n", path);
            return 1;
        }
    }
    at++; /* the single whitespace after maxval */
    if (rank != 4 || shape[0] != 1 || shape[1] != 1) {
        fprintf(stderr, "%s: an image can only feed an input of shape [1, 1, H, W]\n", path);
        return 1;
    }
    if (w != shape[3] || h != shape[2] || maxval != 255 || at > len || len - at < (size_t)w * h) {
        fprintf(stderr, "%s: the image is %ux%u (maxval %u), the input needs %ux%u 8-bit\n", path, w, h,
                maxval, (unsigned)shape[3], (unsigned)shape[2]);
        return 1;
    }
    for (i = 0; i < (size_t)w * h; i++)
        out[i] = ((float)b[at + i] - mean) / scale;
    return 0;
}

int nfc_read_sample(const char *dir, const char *name, const uint32_t *shape, int rank,
                    float mean, float scale, float *out)
{
    char path[1024];
    size_t len = 0, limit = (size_t)count(shape, rank) * 4 + 4096;
    unsigned char *b;
    int rc;
    snprintf(path, sizeof path, "%s/%s.npy", dir, name);
    b = slurp(path, limit, &len);
    if (b != NULL) {
        rc = read_npy(path, b, len, shape, rank, out);
        free(b);
        return rc;
    }
    snprintf(path, sizeof path, "%s/%s.pgm", dir, name);
    b = slurp(path, limit, &len);
    if (b != NULL) {
        rc = read_pgm(path, b, len, shape, rank, mean, scale, out);
        free(b);
        return rc;
    }
    fprintf(stderr, "%s: no file for input '%s' (looked for %s.npy and %s.pgm; convert PNG to PGM)\n",
            dir, name, name, name);
    return 1;
}

int nfc_write_npy(const char *path, const char *descr, const uint32_t *shape, int rank,
                  const void *data, size_t bytes)
{
    char header[256], dims[96] = "";
    int i, n;
    FILE *f;
    for (i = 0; i < rank; i++) {
        char d[16];
        snprintf(d, sizeof d, i + 1 < rank ? "%u, " : (rank == 1 ? "%u," : "%u"), (unsigned)shape[i]);
        strncat(dims, d, sizeof dims - strlen(dims) - 1);
    }
    n = snprintf(header, sizeof header, "{'descr': '%s', 'fortran_order': False, 'shape': (%s), }",
                 descr, dims);
    /* pad with spaces so data starts at a multiple of 64, then a newline */
    while ((10 + n + 1) % 64 != 0)
        header[n++] = ' ';
    header[n++] = '\n';
    f = fopen(path, "wb");
    if (f == NULL) {
        fprintf(stderr, "cannot write %s\n", path);
        return 1;
    }
    fwrite("\x93NUMPY\x01\x00", 1, 8, f);
    fputc(n & 0xff, f);
    fputc((n >> 8) & 0xff, f);
    fwrite(header, 1, (size_t)n, f);
    if (fwrite(data, 1, bytes, f) != bytes || fclose(f) != 0) {
        fprintf(stderr, "cannot write %s\n", path);
        return 1;
    }
    return 0;
}
