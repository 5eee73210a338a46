/*
 * flow_demo: runs a NanoFlowNet compiled by nfc on two frames and writes the optical flow as a
 * colour-wheel picture (hue = direction, saturation = speed) next to them, as FRAMES/flow.png;
 * then, over the sequence frame0.pgm, frame1.pgm, frame2.pgm, ... in FRAMES, prints for every
 * consecutive pair the balance error (flow magnitude left minus right) and the yaw-rate command
 * the drone would fly (runtime/nfc_control.h, the NanoFlowNet paper's gains), DT seconds apart.
 *
 *   make -C examples/flow_demo BUILD=$PWD/build NET=nanoflownet_s
 *   examples/flow_demo/flow_demo build examples/frames [DT]  # writes examples/frames/flow.png
 *
 * FRAMES holds the network's two inputs (frame0.pgm, frame1.pgm) and optionally more frames;
 * the network has one output, the flow [1, 2, h, w] in its training units, shown upsampled to
 * the frames' size.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include NET_HEADER
#include "runtime/host/nfc_io.h"
#include "runtime/nfc_control.h"

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define FN(suffix) CAT(NET, suffix)
#define MACRO(suffix) CAT(NETU, suffix)

/* ---- a minimal PNG writer: RGB, 8 bits, zlib "stored" blocks (no compression library) ---- */
static uint32_t crc_table[256];

static void crc_init(void)
{
    uint32_t n, k, c;
    for (n = 0; n < 256; n++) {
        c = n;
        for (k = 0; k < 8; k++)
            c = c & 1 ? 0xedb88320u ^ (c >> 1) : c >> 1;
        crc_table[n] = c;
    }
}

static uint32_t crc(uint32_t c, const unsigned char *b, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++)
        c = crc_table[(c ^ b[i]) & 0xff] ^ (c >> 8);
    return c;
}

static void be32(unsigned char *p, uint32_t v)
{
    p[0] = (unsigned char)(v >> 24);
    p[1] = (unsigned char)(v >> 16);
    p[2] = (unsigned char)(v >> 8);
    p[3] = (unsigned char)v;
}

static void chunk(FILE *f, const char *type, const unsigned char *data, uint32_t n)
{
    unsigned char head[8];
    uint32_t c;
    be32(head, n);
    memcpy(head + 4, type, 4);
    fwrite(head, 1, 8, f);
    if (n > 0)
        fwrite(data, 1, n, f);
    c = crc(0xffffffffu, head + 4, 4);
    if (n > 0)
        c = crc(c, data, n);
    c ^= 0xffffffffu;
    be32(head, c);
    fwrite(head, 1, 4, f);
}

static int write_png(const char *path, int w, int h, const unsigned char *rgb)
{
    const size_t raw_len = (size_t)h * (3 * (size_t)w + 1);
    const size_t blocks = (raw_len + 65534) / 65535;
    unsigned char *raw = (unsigned char *)malloc(raw_len), *z;
    unsigned char ihdr[13] = {0};
    size_t i, at = 2, zlen = 2 + raw_len + 5 * blocks + 4;
    uint32_t a = 1, b = 0;
    FILE *f;
    int y;
    z = (unsigned char *)malloc(zlen);
    if (raw == NULL || z == NULL)
        return 1;
    for (y = 0; y < h; y++) {
        raw[(size_t)y * (3 * (size_t)w + 1)] = 0; /* filter: none */
        memcpy(raw + (size_t)y * (3 * (size_t)w + 1) + 1, rgb + (size_t)y * 3 * (size_t)w, 3 * (size_t)w);
    }
    z[0] = 0x78;
    z[1] = 0x01;
    for (i = 0; i < raw_len; i += 65535) {
        const size_t n = raw_len - i < 65535 ? raw_len - i : 65535;
        z[at++] = i + n == raw_len ? 1 : 0;
        z[at++] = (unsigned char)n;
        z[at++] = (unsigned char)(n >> 8);
        z[at++] = (unsigned char)~n;
        z[at++] = (unsigned char)(~n >> 8);
        memcpy(z + at, raw + i, n);
        at += n;
    }
    for (i = 0; i < raw_len; i++) {
        a = (a + raw[i]) % 65521;
        b = (b + a) % 65521;
    }
    be32(z + at, (b << 16) | a);
    be32(ihdr, (uint32_t)w);
    be32(ihdr + 4, (uint32_t)h);
    ihdr[8] = 8;
    ihdr[9] = 2; /* RGB */
    f = fopen(path, "wb");
    if (f == NULL)
        return 1;
    crc_init();
    fwrite("\x89PNG\r\n\x1a\n", 1, 8, f);
    chunk(f, "IHDR", ihdr, 13);
    chunk(f, "IDAT", z, (uint32_t)zlen);
    chunk(f, "IEND", NULL, 0);
    free(raw);
    free(z);
    return fclose(f) != 0;
}

/* hue (0..1), saturation and value to RGB */
static void hsv(double hue, double s, double v, unsigned char *rgb)
{
    const double h6 = fmod(hue, 1.0) * 6.0, f = h6 - floor(h6);
    const double p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
    double r, g, b;
    switch ((int)h6) {
    case 0: r = v; g = t; b = p; break;
    case 1: r = q; g = v; b = p; break;
    case 2: r = p; g = v; b = t; break;
    case 3: r = p; g = q; b = v; break;
    case 4: r = t; g = p; b = v; break;
    default: r = v; g = p; b = q; break;
    }
    rgb[0] = (unsigned char)(r * 255 + 0.5);
    rgb[1] = (unsigned char)(g * 255 + 0.5);
    rgb[2] = (unsigned char)(b * 255 + 0.5);
}

static float frame0[MACRO(_FRAME0_ELEMENTS)], frame1[MACRO(_FRAME1_ELEMENTS)];
static int16_t codes0[MACRO(_FRAME0_ELEMENTS)], codes1[MACRO(_FRAME1_ELEMENTS)];
static int16_t flow_codes[MACRO(_FLOW_ELEMENTS)];
static float flow[MACRO(_FLOW_ELEMENTS)];

/* Runs the network on frames `a` and `b` of `dir` into flow_codes; 0 when it did. */
static int flow_of(const char *dir, const char *a, const char *b)
{
    const uint32_t shape[4] = {1, 1, FRAME_H, FRAME_W};
    if (nfc_read_sample(dir, a, shape, 4, MACRO(_INPUT_NORM_MEAN), MACRO(_INPUT_NORM_SCALE), frame0) ||
        nfc_read_sample(dir, b, shape, 4, MACRO(_INPUT_NORM_MEAN), MACRO(_INPUT_NORM_SCALE), frame1))
        return 1;
    /* the code buffers are int16-sized; the API's own code type is narrower or equal */
    FN(_quantize_frame0)(frame0, (void *)codes0);
    FN(_quantize_frame1)(frame1, (void *)codes1);
    return FN(_run)((void *)codes0, (void *)codes1, (void *)flow_codes);
}

/* Whether `dir` holds frame `k` (as .pgm or .npy). */
static int has_frame(const char *dir, uint32_t k)
{
    char path[1024];
    FILE *f;
    snprintf(path, sizeof path, "%s/frame%u.pgm", dir, (unsigned)k);
    f = fopen(path, "rb");
    if (f == NULL) {
        snprintf(path, sizeof path, "%s/frame%u.npy", dir, (unsigned)k);
        f = fopen(path, "rb");
    }
    if (f != NULL)
        fclose(f);
    return f != NULL;
}

/* Prints the balance error and yaw-rate command of every consecutive pair of the sequence. */
static int control(const char *dir, float dt)
{
    nfc_yaw_control yaw;
    char a[32], b[32];
    uint32_t k;
    nfc_yaw_init(&yaw, NFC_YAW_KP, NFC_YAW_KD);
    for (k = 1; has_frame(dir, k); k++) {
        float e, rate;
        snprintf(a, sizeof a, "frame%u", (unsigned)(k - 1));
        snprintf(b, sizeof b, "frame%u", (unsigned)k);
        if (flow_of(dir, a, b) != 0)
            return 1;
        e = nfc_balance_error(flow_codes, MACRO(_FLOW_CODE_BYTES), FLOW_H, FLOW_W, (float)MACRO(_FLOW_SCALE));
        rate = nfc_yaw_rate(&yaw, e, dt);
        printf("pair %u (%s, %s): balance error %.6f, yaw-rate command %.6f\n", (unsigned)(k - 1), a, b, e, rate);
    }
    return 0;
}

int main(int argc, char **argv)
{
    /* the frames' and the flow's geometry: frames [1, 1, H, W], flow [1, 2, h, w] */
    const uint32_t fh = FRAME_H, fw = FRAME_W, oh = FLOW_H, ow = FLOW_W;
    char path[1024];
    unsigned char *rgb;
    double most = 1e-6;
    float dt = 0.18f; /* 5.57 frames/s, the paper's rate on the drone */
    uint32_t x, y;
    if (argc != 3 && argc != 4) {
        fprintf(stderr, "usage: %s BUILD FRAMES_DIR [DT]  (writes FRAMES_DIR/flow.png; DT: seconds between frames, default 0.18)\n", argv[0]);
        return 2;
    }
    if (argc == 4 && (dt = (float)atof(argv[3])) <= 0.0f) {
        fprintf(stderr, "%s: DT must be a positive number of seconds\n", argv[0]);
        return 2;
    }
    snprintf(path, sizeof path, "%s/%s_L3_Flash_Const.dat", argv[1], NET_NAME);
    if (FN(_construct)(path) != 0 || flow_of(argv[2], "frame0", "frame1") != 0) {
        fprintf(stderr, "%s: the network failed (weight image %s)\n", argv[0], path);
        return 1;
    }
    FN(_dequantize_flow)((void *)flow_codes, flow);
    rgb = (unsigned char *)malloc((size_t)fh * fw * 3);
    if (rgb == NULL)
        return 1;
    for (y = 0; y < oh * ow; y++) {
        const double m = sqrt((double)flow[y] * flow[y] + (double)flow[oh * ow + y] * flow[oh * ow + y]);
        most = m > most ? m : most;
    }
    for (y = 0; y < fh; y++)
        for (x = 0; x < fw; x++) {
            const uint32_t i = (y * oh / fh) * ow + x * ow / fw;
            const double u = flow[i], v = flow[oh * ow + i];
            const double hue = (atan2(-v, -u) / 3.14159265358979 + 1) / 2;
            hsv(hue, sqrt(u * u + v * v) / most, 1.0, rgb + 3 * ((size_t)y * fw + x));
        }
    snprintf(path, sizeof path, "%s/flow.png", argv[2]);
    if (write_png(path, (int)fw, (int)fh, rgb) != 0) {
        fprintf(stderr, "cannot write %s\n", path);
        return 1;
    }
    printf("wrote %s (largest flow %.2f, in the network's output units)\n", path, most);
    free(rgb);
    {
        const int rc = control(argv[2], dt);
        FN(_destruct)();
        return rc;
    }
}
