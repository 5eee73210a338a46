/*
 * NanoFlowNet's use on the drone, from the network's output codes: the balance error of the
 * optical flow (the sum of flow magnitudes over the left half of the image minus the right
 * half) and the yaw-rate command k_p e + k_d de/dt that turns the drone away from the side
 * with more flow (k_p = 0.0126, k_d = 0.0018, as in the NanoFlowNet paper). Portable C99;
 * on GAP8 the float arithmetic is the compiler's (a few thousand operations per frame).
 */
#ifndef NFC_CONTROL_H
#define NFC_CONTROL_H

#include <stdint.h>

/** The paper's proportional and derivative gains. */
#define NFC_YAW_KP 0.0126f
#define NFC_YAW_KD 0.0018f

/** The balance error of a flow field given as codes: `flow` is [2, h, w] (u, then v), `bytes`
 *  per code (1: int8, 2: int16), `scale` the real value of one code. Columns x < w / 2 are the
 *  left half, x >= (w + 1) / 2 the right (the middle column of an odd width is neither). */
float nfc_balance_error(const void *flow, uint32_t bytes, uint32_t h, uint32_t w, float scale);

/** A PD controller on the balance error. */
typedef struct {
    float kp, kd;
    float previous; /* the last error */
    int primed;     /* a previous error exists */
} nfc_yaw_control;

/** A controller with gains `kp`, `kd` and no history. */
void nfc_yaw_init(nfc_yaw_control *c, float kp, float kd);

/** The yaw-rate command for error `e`, `dt` seconds after the previous one (the derivative term
 *  is 0 on the first call). */
float nfc_yaw_rate(nfc_yaw_control *c, float e, float dt);

#endif
