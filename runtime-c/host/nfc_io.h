/* File helpers of the host program: sample inputs (.npy float32 or 8-bit .pgm) and .npy output. */
#ifndef NFC_IO_H
#define NFC_IO_H

#include <stddef.h>
#include <stdint.h>

/* Reads input `name` of a sample folder (dir/name.npy or dir/name.pgm) as `elements` floats of
 * shape `shape` (rank dims); an image becomes (pixel - mean) / scale and must be [1, 1, H, W].
 * Prints what is wrong and returns nonzero on failure. */
int nfc_read_sample(const char *dir, const char *name, const uint32_t *shape, int rank,
                    float mean, float scale, float *out);

/* Writes a C-order .npy file; descr is the NumPy type ('<f4', '|i1', '|u1', '<i2'). */
int nfc_write_npy(const char *path, const char *descr, const uint32_t *shape, int rank,
                  const void *data, size_t bytes);

#endif
