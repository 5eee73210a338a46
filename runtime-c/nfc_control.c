/* NanoFlowNet's balance error and yaw-rate command: see nfc_control.h. */
#include "nfc_control.h"

/* sqrt(x) for x >= 0 by Newton's iteration from a power-of-two guess: no libm (GAP8's
 * applications do not link one by default), float precision after the last step. */
static float root(float x)
{
    float r = 1.0f;
    int i;
    if (x <= 0.0f)
        return 0.0f;
    while (r * r < x)
        r *= 2.0f;
    for (i = 0; i < 24; i++) {
        const float next = 0.5f * (r + x / r);
        if (next >= r)
            break;
        r = next;
    }
    return r;
}

static float code_at(const void *codes, uint32_t bytes, uint32_t i)
{
    return bytes == 2 ? (float)((const int16_t *)codes)[i] : (float)((const int8_t *)codes)[i];
}

float nfc_balance_error(const void *flow, uint32_t bytes, uint32_t h, uint32_t w, float scale)
{
    const uint32_t plane = h * w, half = w / 2;
    float left = 0.0f, right = 0.0f;
    uint32_t y, x;
    for (y = 0; y < h; y++)
        for (x = 0; x < w; x++) {
            const uint32_t i = y * w + x;
            const float u = code_at(flow, bytes, i), v = code_at(flow, bytes, plane + i);
            const float m = root(u * u + v * v);
            if (x < half)
                left += m;
            else if (x >= w - half)
                right += m;
        }
    return (left - right) * scale;
}

void nfc_yaw_init(nfc_yaw_control *c, float kp, float kd)
{
    c->kp = kp;
    c->kd = kd;
    c->previous = 0.0f;
    c->primed = 0;
}

float nfc_yaw_rate(nfc_yaw_control *c, float e, float dt)
{
    const float de = c->primed && dt > 0.0f ? (e - c->previous) / dt : 0.0f;
    c->previous = e;
    c->primed = 1;
    return c->kp * e + c->kd * de;
}
