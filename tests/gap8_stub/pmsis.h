/*
 * A stub of the GAP SDK's PMSIS core API (gap_sdk's `pmsis.h`), for tests only. It declares, with
 * the SDK's signatures, exactly what `pmsis.h` gives an application on GAP8 and nfc uses: devices,
 * tasks, the cluster and its team, the cluster DMA, the L1/L2 allocators, the performance counters
 * and the kickoff. Like the SDK's, it does NOT bring the BSP: the HyperRAM, flash and filesystem
 * drivers are in bsp/ram.h, bsp/fs.h and the headers under bsp/, so a source that calls them
 * without including them fails to compile (the tests build with
 * -Werror=implicit-function-declaration). The GAP8 compiler's builtins are in gap8_builtins.h.
 */
#ifndef NFC_TEST_PMSIS_STUB_H
#define NFC_TEST_PMSIS_STUB_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

/* devices and tasks */
struct pi_device {
    void *api;
    void *config;
    void *data;
};
typedef struct pi_task {
    struct pi_task *next;
    uintptr_t arg[2];
    uint32_t data[8];
} pi_task_t;
void pi_open_from_conf(struct pi_device *device, void *conf);
pi_task_t *pi_task_block(pi_task_t *task);
void pi_task_wait_on(pi_task_t *task);

/* the cluster: a task runs on core 0 with its own stacks, the team forks onto the others */
struct pi_cluster_conf {
    int id;
};
struct pi_cluster_task {
    void (*entry)(void *);
    void *arg;
    void *stacks;
    uint32_t stack_size;       /* core 0's stack, bytes (0: the OS default) */
    uint32_t slave_stack_size; /* each other core's stack, bytes (0: the OS default) */
    int nb_cores;
    pi_task_t *completion_callback;
    int stack_allocated;
    struct pi_cluster_task *next;
};
void pi_cluster_conf_init(struct pi_cluster_conf *conf);
int pi_cluster_open(struct pi_device *device);
int pi_cluster_close(struct pi_device *device);
struct pi_cluster_task *pi_cluster_task(struct pi_cluster_task *task, void (*entry)(void *), void *arg);
int pi_cluster_send_task_to_cl(struct pi_device *device, struct pi_cluster_task *task);
void pi_cl_team_fork(int nb_cores, void (*entry)(void *), void *arg);
void pi_cl_team_barrier(void);
uint32_t pi_core_id(void);

/* the cluster DMA (mchan): L2 <-> L1 */
typedef struct {
    uint32_t id;
} pi_cl_dma_cmd_t;
typedef enum { PI_CL_DMA_DIR_LOC2EXT = 0, PI_CL_DMA_DIR_EXT2LOC = 1 } pi_cl_dma_dir_e;
void pi_cl_dma_cmd(uint32_t ext, uint32_t loc, uint32_t size, pi_cl_dma_dir_e dir, pi_cl_dma_cmd_t *cmd);
void pi_cl_dma_cmd_2d(uint32_t ext, uint32_t loc, uint32_t size, uint32_t stride, uint32_t length,
                      pi_cl_dma_dir_e dir, pi_cl_dma_cmd_t *cmd);
void pi_cl_dma_cmd_wait(pi_cl_dma_cmd_t *cmd);

/* memory */
void *pi_cl_l1_malloc(struct pi_device *device, uint32_t size);
void pi_cl_l1_free(struct pi_device *device, void *chunk, uint32_t size);
void *pi_l2_malloc(uint32_t size);
void pi_l2_free(void *chunk, uint32_t size);

/* performance counters: each core's own, stopped until pi_perf_start on that core */
typedef enum { PI_PERF_ACTIVE_CYCLES = 0, PI_PERF_INSTR = 1, PI_PERF_CYCLES = 16 } pi_perf_event_e;
void pi_perf_conf(unsigned events);
void pi_perf_reset(void);
void pi_perf_start(void);
void pi_perf_stop(void);
unsigned int pi_perf_read(int id);

/* the application's start and end */
void pmsis_exit(int err);
int pmsis_kickoff(void *arg);

#endif
