/*
 * A stub of the GAP SDK's bsp/ram.h (the external RAM driver), for tests only: the types and
 * prototypes nfc uses, with the SDK's signatures; static inline where the SDK has them (their
 * bodies go through the driver's table, as the SDK's do, so a caller compiles against the same
 * kind of declaration).
 */
#ifndef NFC_TEST_BSP_RAM_H
#define NFC_TEST_BSP_RAM_H

#include "pmsis.h"

typedef struct pi_ram_api {
    int (*open)(struct pi_device *device);
    void (*close)(struct pi_device *device);
    void (*copy_async)(struct pi_device *device, uint32_t pi_ram_addr, void *data, uint32_t size,
                       int ext2loc, pi_task_t *task);
    int (*alloc)(struct pi_device *device, uint32_t *addr, uint32_t size);
    int (*free)(struct pi_device *device, uint32_t addr, uint32_t size);
} pi_ram_api_t;

struct pi_ram_conf {
    pi_ram_api_t *api;
};

typedef struct pi_cl_ram_req_s {
    struct pi_device *device;
    void *addr;
    uint32_t pi_ram_addr;
    uint32_t size;
    int32_t stride;
    uint32_t length;
    pi_task_t event;
    struct pi_cl_ram_req_s *next;
    uint8_t done;
    unsigned char cid;
    unsigned char ext2loc;
    unsigned char is_2d;
} pi_cl_ram_req_t;

int32_t pi_ram_open(struct pi_device *device);
static inline void pi_ram_close(struct pi_device *device)
{
    ((pi_ram_api_t *)device->api)->close(device);
}
static inline int pi_ram_alloc(struct pi_device *device, uint32_t *addr, uint32_t size)
{
    return ((pi_ram_api_t *)device->api)->alloc(device, addr, size);
}
static inline int pi_ram_free(struct pi_device *device, uint32_t addr, uint32_t size)
{
    return ((pi_ram_api_t *)device->api)->free(device, addr, size);
}
static inline void pi_ram_copy(struct pi_device *device, uint32_t pi_ram_addr, void *data,
                               uint32_t size, int ext2loc)
{
    pi_task_t task;
    ((pi_ram_api_t *)device->api)->copy_async(device, pi_ram_addr, data, size, ext2loc,
                                              pi_task_block(&task));
    pi_task_wait_on(&task);
}
static inline void pi_ram_write(struct pi_device *device, uint32_t pi_ram_addr, void *data,
                                uint32_t size)
{
    pi_ram_copy(device, pi_ram_addr, data, size, 0);
}
static inline void pi_ram_read(struct pi_device *device, uint32_t pi_ram_addr, void *data,
                               uint32_t size)
{
    pi_ram_copy(device, pi_ram_addr, data, size, 1);
}
void pi_cl_ram_copy(struct pi_device *device, uint32_t pi_ram_addr, void *addr, uint32_t size,
                    int ext2loc, pi_cl_ram_req_t *req);
void pi_cl_ram_copy_2d(struct pi_device *device, uint32_t pi_ram_addr, void *addr, uint32_t size,
                       uint32_t stride, uint32_t length, int ext2loc, pi_cl_ram_req_t *req);
static inline void pi_cl_ram_copy_wait(pi_cl_ram_req_t *req)
{
    while (!*(volatile uint8_t *)&req->done) {
    }
}

#endif
