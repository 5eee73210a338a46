/* A stub of the GAP SDK's bsp/flash/hyperflash.h, for tests only (the SDK's signatures). */
#ifndef NFC_TEST_BSP_FLASH_HYPERFLASH_H
#define NFC_TEST_BSP_FLASH_HYPERFLASH_H

#include "bsp/flash.h"

struct pi_hyperflash_conf {
    struct pi_flash_conf flash;
    int hyper_itf;
    int hyper_cs;
    uint32_t baudrate;
    int xip_en;
    char skip_pads_config;
};
void pi_hyperflash_conf_init(struct pi_hyperflash_conf *conf);

#endif
