/*
 * nfc runtime: the small C layer the generated network links.
 *
 * The generated code describes one inference as data (a table of steps: DMA transfers and
 * kernel calls, see nfc_step) and per-layer kernel functions. nfc_exec() walks the table. The
 * memory spaces, the DMA engines and the cluster are provided by a backend chosen at compile time:
 *
 *   runtime-c/host/  memcpy DMA, the 8 cluster cores run one after another, L1 and L2 allocated at
 *                    exactly the planned budgets with guard bytes checked after every layer
 *   runtime-c/gap8/  PMSIS: pi_cl_dma_cmd_2d, pi_cl_ram_copy_2d, pi_cl_team_fork and
 *                    pi_cl_team_barrier, performance counters
 *   runtime-c/gap8-bare/  the same without the SDK: mchan and event-unit registers
 *
 * Where the cores run at once (NFC_TEAM: the GAP8 backends, and the host built with
 * NFC_HOST_THREADS) the executor forks once per layer and separates the layer's kernels by
 * barriers; elsewhere it forks once per kernel and the cores run one after another.
 *   runtime-c/rv32/  one emulated RV32IMAC core (qemu-system-riscv32 -machine virt): L1/L2/L3 as
 *                    static regions of the budgets' sizes, copy DMA, the 8 cores one after
 *                    another, and the instructions each core's kernel share and each copy retire
 */
#ifndef NFC_RUNTIME_H
#define NFC_RUNTIME_H

#include <stddef.h>
#include <stdint.h>

/** Cores of the GAP8 cluster: every kernel splits its tile between them. */
#define NFC_CORES 8

/** Transfers the GAP8 backend keeps in flight per engine; when an engine has this many, the
 *  executor waits for its oldest first. nfc's timing simulation models the same limit
 *  (target::DMA_QUEUE, checked equal by the tests). */
#define NFC_DMA_QUEUE 8

/** Memory spaces a step addresses; caller buffer n is NFC_CALLER + n. */
enum nfc_space { NFC_L1 = 0, NFC_L2 = 1, NFC_L3 = 2, NFC_FLASH = 3, NFC_CALLER = 4 };

/** DMA engines: the cluster DMA moves L2 <-> L1, the micro-DMA moves L3/flash <-> L2. */
enum nfc_engine { NFC_CLUSTER_DMA = 0, NFC_MICRO_DMA = 1 };

/** Step kinds. */
enum nfc_step_kind { NFC_STEP_DMA = 0, NFC_STEP_KERNEL = 1 };

/** A transfer: `chunks` runs of `chunk` bytes, the source advancing by src_stride and the
 *  destination by dst_stride between runs. Offsets are bytes into the named spaces. */
typedef struct {
    uint8_t engine, src_space, dst_space;
    uint32_t src, dst, chunks, chunk, src_stride, dst_stride;
} nfc_dma;

/** A kernel call on one tile: output rows [o0, o1) and channels [c0, c1), input channels
 *  [k0, k1) and rows [i0, i1) as loaded, the GAP8 1x1 form's split between the cores (cs column
 *  segments per row x gs chunks of the 8-channel groups; 0 for other kernels), and the L1
 *  offsets of its buffers. */
typedef struct {
    uint16_t o0, o1, c0, c1, k0, k1, i0, i1;
    uint8_t first, last, cs, gs;
    uint32_t in, in2, w, out, acc;
} nfc_tile;

/** One step of the schedule. Before issuing it, the executor waits for wait[e] on each engine e:
 *  the token of the last transfer on that engine the step depends on (0: none). A transfer's
 *  token is its step index + 1; each engine completes its transfers in order, so waiting for one
 *  token also waits for every earlier transfer on that engine. A kernel has no token: the
 *  executor continues only when it is done. A transfer with `deferred` set is one of a tail of
 *  transfers directly before a kernel that core 0 issues after releasing the cores into that
 *  kernel, while they compute (the kernel does not wait for it and its tokens cover its waits). */
typedef struct {
    uint8_t kind;
    uint8_t deferred;
    uint16_t layer;
    uint32_t wait[2];
    union {
        nfc_dma dma;
        nfc_tile tile;
    } u;
} nfc_step;

/* The step table's layout, checked at compile time on every target (STEP_BYTES in
 * compiler/src/emit/mod.rs sizes the rv32 code region by it): a 1-byte kind, a 1-byte deferred
 * flag, a 2-byte layer, the
 * two wait tokens, then the union at 4-byte alignment. */
_Static_assert(sizeof(nfc_dma) == 28, "nfc_dma layout");
_Static_assert(sizeof(nfc_tile) == 40, "nfc_tile layout");
_Static_assert(sizeof(nfc_step) == 52, "nfc_step layout: update STEP_BYTES in emit/mod.rs");
_Static_assert(offsetof(nfc_step, deferred) == 1 && offsetof(nfc_step, layer) == 2 &&
                   offsetof(nfc_step, wait) == 4 &&
                   offsetof(nfc_step, u) == 12,
               "nfc_step field offsets");
_Static_assert(offsetof(nfc_tile, first) == 16 && offsetof(nfc_tile, in) == 20, "nfc_tile field offsets");

/** What a kernel function receives (the same for every core); nfc_fork's argument is always one. */
typedef struct {
    const nfc_tile *tile;
    uint8_t *l1;
    /** the layer whose kernel this is (a fused pair's first layer runs in the second's steps) */
    uint32_t layer;
} nfc_call;

/** A layer output the debug build can dump after its layer: bytes at an offset of a space. */
typedef struct {
    uint16_t layer;
    uint16_t tensor;
    uint8_t space;
    uint32_t offset, bytes;
} nfc_dump;

/** Everything nfc_exec needs to know about a generated network. */
typedef struct {
    const char *name;
    const nfc_step *steps;
    uint32_t n_steps;
    /** first step of each layer; n_layers + 1 entries */
    const uint32_t *layer_start;
    uint32_t n_layers;
    const char *const *layer_names;
    void (*const *kernels)(void *);
    const nfc_dump *dumps;
    uint32_t n_dumps;
    /** bytes of L1, L2 and L3 the plan uses, and of the weight image */
    uint32_t l1_bytes, l2_bytes, l3_bytes, flash_bytes;
    uint32_t n_io;
    const uint32_t *io_bytes;
} nfc_network;

/** Base pointers and sizes of the memory spaces of one running network. */
typedef struct {
    uint8_t *base[NFC_CALLER];
    uint32_t size[NFC_CALLER];
} nfc_memory;

/* ---- provided by the backend ---- */

/** Allocates L1, L2 and L3 for `net` (host: at exactly the planned sizes, with guard bytes).
 *  Returns 0 on success. The weight image is loaded separately (nfc_load_image). */
int nfc_memory_init(nfc_memory *mem, const nfc_network *net);
/** Frees what nfc_memory_init allocated. */
void nfc_memory_free(nfc_memory *mem);
/** Reads the weight image file into the flash space. Returns 0 on success. (host and rv32:
 *  host/nfc_files.c) */
int nfc_load_image(nfc_memory *mem, const nfc_network *net, const char *path);
/** Writes the outputs of `layer` the schedule keeps in L2 or L3 to nfc_dump_dir/<tensor>.bin
 *  when nfc_dump_dir is set (host and rv32: host/nfc_files.c). */
void nfc_dump_layer(const nfc_network *net, const nfc_memory *mem, uint32_t layer);
/** Starts transfer `token` (its step index + 1) on its engine, asynchronously where the backend
 *  can. */
void nfc_dma_start(const nfc_dma *d, uint8_t *dst, const uint8_t *src, uint32_t token);
/** Waits until transfer `token` on `engine`, and every transfer started before it on that
 *  engine, is complete. */
void nfc_dma_wait(uint32_t engine, uint32_t token);
/** Waits for every started transfer (the end of a layer). */
void nfc_dma_wait_all(void);
/** Runs fn(arg) on every cluster core and returns when all are done. */
void nfc_fork(void (*fn)(void *), void *arg);
#ifdef NFC_TEAM
/** Inside a fork, waits until every core has reached it (the backends whose cores run at once,
 *  which build with NFC_TEAM: GAP8's hardware barrier, the host's threads). */
void nfc_barrier(void);
#endif
/** The calling core's index, 0 .. NFC_CORES - 1. */
int nfc_core_id(void);
/** A free-running cycle (or time) counter for profiling. */
uint32_t nfc_cycles(void);
/** Called after every layer: checks guards (host) and dumps the layer's outputs when asked.
 *  Returns 0 when all is well. */
int nfc_layer_done(const nfc_network *net, const nfc_memory *mem, uint32_t layer);
/** Reports a fatal runtime error (host: prints and exits). */
void nfc_fail(const char *what);
/** Writes the per-layer instruction counts of the last inference to `path` (rv32 backend; the
 *  others say they do not count and return nonzero). Returns 0 on success. */
int nfc_profile_write(const nfc_network *net, const char *path);
/** Runs nfc_exec where the backend runs the schedule (host: here; GAP8: on the cluster's
 *  master core, with the kernels forked to all 8 cores). */
int nfc_run(const nfc_network *net, nfc_memory *mem, uint8_t *const *io);

/* ---- provided by nfc_exec.c ---- */

/** Checks the whole step table against the memories the runtime has (every transfer inside its
 *  spaces and on an engine that connects them, every layer, kernel and wait token one the
 *  network has), once, before the first inference: nfc_exec and the backends rely on it. Reports the first problem through nfc_fail and returns
 *  nonzero. */
int nfc_exec_check(const nfc_network *net, const nfc_memory *mem);

/** Runs one inference: every step of `net` with the caller's input and output buffers
 *  (in network order: inputs, then outputs), which must be at least io_bytes long. The table
 *  must have passed nfc_exec_check. Returns 0, or the failing layer + 1. */
int nfc_exec(const nfc_network *net, nfc_memory *mem, uint8_t *const *io);

/** The name of a memory space, for messages ("L1", "L2", "L3", "flash", "a caller buffer"). */
const char *nfc_space_name(uint32_t space);

/** Where the debug build writes layer dumps (NULL: no dumps). */
extern const char *nfc_dump_dir;

#endif
