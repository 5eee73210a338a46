/*
 * A host stand-in for the GAP SDK whose cluster cannot start a task, for tests only: the devices
 * open, the HyperRAM is a host buffer, the read-only filesystem reads files from the current
 * directory, and pi_cluster_send_task_to_cl returns -1 as pulp-os does when the task's stacks
 * cannot be allocated in L1. The board application built on it must construct, then fail the
 * inference with an error exit instead of reporting a task that never ran.
 */
#include <stdlib.h>
#include <string.h>

#include "pmsis.h"
#include "bsp/flash/hyperflash.h"
#include "bsp/fs.h"
#include "bsp/fs/readfs.h"
#include "bsp/ram.h"
#include "bsp/ram/hyperram.h"

struct pi_fs_file_s {
    FILE *f;
};

static uint8_t hyperram[1 << 22];
static uint32_t hyperram_used;

static int ram_open(struct pi_device *device) { (void)device; return 0; }
static void ram_close(struct pi_device *device) { (void)device; }
static void ram_copy_async(struct pi_device *device, uint32_t addr, void *data, uint32_t size,
                           int ext2loc, pi_task_t *task)
{
    (void)device;
    (void)task;
    if (ext2loc)
        memcpy(data, hyperram + addr, size);
    else
        memcpy(hyperram + addr, data, size);
}
static int ram_alloc(struct pi_device *device, uint32_t *addr, uint32_t size)
{
    (void)device;
    if (size > sizeof hyperram - hyperram_used)
        return -1;
    *addr = hyperram_used;
    hyperram_used += (size + 3u) & ~3u;
    return 0;
}
static int ram_free(struct pi_device *device, uint32_t addr, uint32_t size)
{
    (void)device;
    (void)addr;
    (void)size;
    return 0;
}
static pi_ram_api_t ram_api = {ram_open, ram_close, ram_copy_async, ram_alloc, ram_free};

void pi_open_from_conf(struct pi_device *device, void *conf) { device->config = conf; }
pi_task_t *pi_task_block(pi_task_t *task) { return task; }
void pi_task_wait_on(pi_task_t *task) { (void)task; }
void pi_cluster_conf_init(struct pi_cluster_conf *conf) { conf->id = 0; }
int pi_cluster_open(struct pi_device *device) { (void)device; return 0; }
int pi_cluster_close(struct pi_device *device) { (void)device; return 0; }
struct pi_cluster_task *pi_cluster_task(struct pi_cluster_task *task, void (*entry)(void *), void *arg)
{
    memset(task, 0, sizeof *task);
    task->entry = entry;
    task->arg = arg;
    return task;
}
int pi_cluster_send_task_to_cl(struct pi_device *device, struct pi_cluster_task *task)
{
    (void)device;
    (void)task;
    return -1;
}
void *pi_cl_l1_malloc(struct pi_device *device, uint32_t size) { (void)device; return malloc(size); }
void pi_cl_l1_free(struct pi_device *device, void *chunk, uint32_t size)
{
    (void)device;
    (void)size;
    free(chunk);
}
void *pi_l2_malloc(uint32_t size) { return malloc(size); }
void pi_l2_free(void *chunk, uint32_t size)
{
    (void)size;
    free(chunk);
}
void pi_perf_conf(unsigned events) { (void)events; }
void pi_perf_reset(void) {}
void pi_perf_start(void) {}
void pi_perf_stop(void) {}
unsigned int pi_perf_read(int id) { (void)id; return 0; }
void pmsis_exit(int err) { exit(err); }
int pmsis_kickoff(void *arg)
{
    ((void (*)(void))arg)();
    return 0;
}

int32_t pi_ram_open(struct pi_device *device)
{
    device->api = &ram_api;
    return 0;
}
void pi_hyperram_conf_init(struct pi_hyperram_conf *conf) { memset(conf, 0, sizeof *conf); }
void pi_hyperflash_conf_init(struct pi_hyperflash_conf *conf) { memset(conf, 0, sizeof *conf); }
int32_t pi_flash_open(struct pi_device *device) { (void)device; return 0; }
void pi_readfs_conf_init(struct pi_readfs_conf *conf) { memset(conf, 0, sizeof *conf); }
int32_t pi_fs_mount(struct pi_device *device) { (void)device; return 0; }
pi_fs_file_t *pi_fs_open(struct pi_device *device, const char *file, int flags)
{
    static struct pi_fs_file_s handle;
    (void)device;
    (void)flags;
    handle.f = fopen(file, "rb");
    return handle.f == NULL ? NULL : &handle;
}
void pi_fs_close(pi_fs_file_t *file) { fclose(file->f); }
int32_t pi_fs_read(pi_fs_file_t *file, void *buffer, uint32_t size)
{
    return (int32_t)fread(buffer, 1, size, file->f);
}

/* the cluster never runs: nothing below is reached */
void pi_cl_team_fork(int nb_cores, void (*entry)(void *), void *arg)
{
    (void)nb_cores;
    entry(arg);
}
void pi_cl_team_barrier(void) {}
uint32_t pi_core_id(void) { return 0; }
void pi_cl_dma_cmd(uint32_t ext, uint32_t loc, uint32_t size, pi_cl_dma_dir_e dir, pi_cl_dma_cmd_t *cmd)
{
    (void)ext, (void)loc, (void)size, (void)dir, (void)cmd;
    abort();
}
void pi_cl_dma_cmd_2d(uint32_t ext, uint32_t loc, uint32_t size, uint32_t stride, uint32_t length,
                      pi_cl_dma_dir_e dir, pi_cl_dma_cmd_t *cmd)
{
    (void)ext, (void)loc, (void)size, (void)stride, (void)length, (void)dir, (void)cmd;
    abort();
}
void pi_cl_dma_cmd_wait(pi_cl_dma_cmd_t *cmd) { (void)cmd; abort(); }
void pi_cl_ram_copy(struct pi_device *device, uint32_t pi_ram_addr, void *addr, uint32_t size,
                    int ext2loc, pi_cl_ram_req_t *req)
{
    (void)device, (void)pi_ram_addr, (void)addr, (void)size, (void)ext2loc, (void)req;
    abort();
}
void pi_cl_ram_copy_2d(struct pi_device *device, uint32_t pi_ram_addr, void *addr, uint32_t size,
                       uint32_t stride, uint32_t length, int ext2loc, pi_cl_ram_req_t *req)
{
    (void)device, (void)pi_ram_addr, (void)addr, (void)size, (void)stride, (void)length,
        (void)ext2loc, (void)req;
    abort();
}
