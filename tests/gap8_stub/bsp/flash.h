/* A stub of the GAP SDK's bsp/flash.h, for tests only (the SDK's signatures). */
#ifndef NFC_TEST_BSP_FLASH_H
#define NFC_TEST_BSP_FLASH_H

#include "pmsis.h"

struct pi_flash_conf {
    void *api;
};
int32_t pi_flash_open(struct pi_device *device);
void pi_flash_close(struct pi_device *device);

#endif
