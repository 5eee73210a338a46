/*
 * A stub of the PMSIS API, for tests only: it declares the functions, types and constants the
 * gap8 backend and the generated GAP8 application use, with the signatures of the GAP SDK, so
 * those sources compile (host gcc, and riscv64-unknown-elf-gcc -march=rv32imc) without the SDK.
 * The GAP8 builtins are given portable definitions so the compiler can check their use.
 */
#ifndef NFC_TEST_PMSIS_STUB_H
#define NFC_TEST_PMSIS_STUB_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

struct pi_device { void *config; void *data; };
typedef struct { uint32_t id; } pi_cl_dma_cmd_t;
typedef struct { uint32_t id; } pi_cl_ram_req_t;
typedef enum { PI_CL_DMA_DIR_LOC2EXT = 0, PI_CL_DMA_DIR_EXT2LOC = 1 } pi_cl_dma_dir_e;
struct pi_cluster_conf { int id; };
struct pi_cluster_task { void (*entry)(void *); void *arg; };
typedef struct { int fd; } pi_fs_file_t;
struct pi_hyperram_conf { int id; };
struct pi_readfs_conf { struct { struct pi_device *flash; } fs; };
struct pi_hyperflash_conf { int id; };
#define PI_PERF_CYCLES 0

void pi_cl_dma_cmd(uint32_t ext, uint32_t loc, uint32_t size, pi_cl_dma_dir_e dir, pi_cl_dma_cmd_t *cmd);
void pi_cl_dma_cmd_2d(uint32_t ext, uint32_t loc, uint32_t size, uint32_t stride, uint32_t length,
                      pi_cl_dma_dir_e dir, pi_cl_dma_cmd_t *cmd);
void pi_cl_dma_cmd_wait(pi_cl_dma_cmd_t *cmd);
void pi_cl_ram_copy(struct pi_device *device, uint32_t pi_ram_addr, void *addr, uint32_t size,
                    int ext2loc, pi_cl_ram_req_t *req);
void pi_cl_ram_copy_2d(struct pi_device *device, uint32_t pi_ram_addr, void *addr, uint32_t size,
                       uint32_t stride, uint32_t length, int ext2loc, pi_cl_ram_req_t *req);
void pi_cl_ram_copy_wait(pi_cl_ram_req_t *req);
void pi_cl_team_fork(int nb_cores, void (*entry)(void *), void *arg);
void pi_cl_team_barrier(void);
uint32_t pi_core_id(void);
void *pi_cl_l1_malloc(struct pi_device *device, uint32_t size);
void pi_cl_l1_free(struct pi_device *device, void *chunk, uint32_t size);
void *pi_l2_malloc(uint32_t size);
void pi_l2_free(void *chunk, uint32_t size);
int32_t pi_ram_alloc(struct pi_device *device, uint32_t *addr, uint32_t size);
int32_t pi_ram_free(struct pi_device *device, uint32_t addr, uint32_t size);
void pi_ram_write(struct pi_device *device, uint32_t pi_ram_addr, void *addr, uint32_t size);
int pi_ram_open(struct pi_device *device);
void pi_hyperram_conf_init(struct pi_hyperram_conf *conf);
void pi_readfs_conf_init(struct pi_readfs_conf *conf);
void pi_hyperflash_conf_init(struct pi_hyperflash_conf *conf);
int32_t pi_flash_open(struct pi_device *device);
int32_t pi_fs_mount(struct pi_device *device);
pi_fs_file_t *pi_fs_open(struct pi_device *device, const char *file, int flags);
int32_t pi_fs_read(pi_fs_file_t *file, void *buffer, uint32_t size);
void pi_fs_close(pi_fs_file_t *file);
void pi_cluster_conf_init(struct pi_cluster_conf *conf);
void pi_open_from_conf(struct pi_device *device, void *conf);
int pi_cluster_open(struct pi_device *device);
int pi_cluster_close(struct pi_device *device);
struct pi_cluster_task *pi_cluster_task(struct pi_cluster_task *task, void (*entry)(void *), void *arg);
int pi_cluster_send_task_to_cl(struct pi_device *device, struct pi_cluster_task *task);
void pi_perf_conf(unsigned int events);
void pi_perf_start(void);
unsigned int pi_perf_read(int id);
void pmsis_exit(int err);
int pmsis_kickoff(void *arg);

/* GAP8 builtins, in portable C with the instructions' semantics */
typedef signed char v4s __attribute__((vector_size(4)));
static inline int __builtin_pulp_clip(int x, int lo, int hi) { return x < lo ? lo : (x > hi ? hi : x); }
static inline int __builtin_pulp_clipu(int x, int lo, int hi) { return x < lo ? lo : (x > hi ? hi : x); }
static inline v4s __builtin_pulp_pack4(signed char a, signed char b, signed char c, signed char d)
{
    v4s v = {a, b, c, d};
    return v;
}
typedef unsigned char v4u __attribute__((vector_size(4)));
static inline int __builtin_pulp_sdotusp4(v4u a, v4s b, int acc)
{
    return (int)((unsigned)acc + (unsigned)(a[0] * b[0]) + (unsigned)(a[1] * b[1]) +
                 (unsigned)(a[2] * b[2]) + (unsigned)(a[3] * b[3]));
}
static inline int __builtin_pulp_sdotsp4(v4s a, v4s b, int acc)
{
    return (int)((unsigned)acc + (unsigned)(a[0] * b[0]) + (unsigned)(a[1] * b[1]) +
                 (unsigned)(a[2] * b[2]) + (unsigned)(a[3] * b[3]));
}
static inline int __builtin_pulp_dotusp4(v4u a, v4s b) { return __builtin_pulp_sdotusp4(a, b, 0); }
static inline int __builtin_pulp_dotsp4(v4s a, v4s b) { return __builtin_pulp_sdotsp4(a, b, 0); }

#endif
