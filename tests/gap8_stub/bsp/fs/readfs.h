/* A stub of the GAP SDK's bsp/fs/readfs.h (the read-only filesystem), for tests only. */
#ifndef NFC_TEST_BSP_FS_READFS_H
#define NFC_TEST_BSP_FS_READFS_H

#include "bsp/fs.h"

struct pi_readfs_conf {
    struct pi_fs_conf fs;
};
void pi_readfs_conf_init(struct pi_readfs_conf *conf);

#endif
