/* A stub of the GAP SDK's bsp/ram/hyperram.h, for tests only (the SDK's signatures). */
#ifndef NFC_TEST_BSP_RAM_HYPERRAM_H
#define NFC_TEST_BSP_RAM_HYPERRAM_H

#include "pmsis.h"
#include "bsp/ram.h"

struct pi_hyperram_conf {
    struct pi_ram_conf ram;
    int hyper_itf;
    int hyper_cs;
    char skip_pads_config;
    int ram_start;
    int ram_size;
    uint32_t baudrate;
    int reserve_addr_0;
};
void pi_hyperram_conf_init(struct pi_hyperram_conf *conf);

#endif
