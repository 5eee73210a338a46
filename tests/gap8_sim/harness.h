/* The harness of the simulator's micro-benchmarks (tests/gap8_sim.rs): built with
 * runtime/gap8-bare's start code and linker script, so every cluster core enters
 * nfc_bare_core_main with its stack. Output goes straight to the stdout register, the result
 * through the exit register; no C library. */
#include <stdint.h>

#define REG32(a) (*(volatile uint32_t *)(uintptr_t)(a))
#define EU_BARRIER0 0x10204200u
#define TIMER_CFG 0x10200400u
#define TIMER_COUNT 0x10200408u

static inline uint32_t core_id(void)
{
    uint32_t id;
    __asm__ volatile(".option push\n.option arch, +zicsr\ncsrr %0, mhartid\n.option pop" : "=r"(id));
    return id & 0x1F;
}

static inline uint32_t pccr0(void)
{
    uint32_t v;
    __asm__ volatile(".option push\n.option arch, +zicsr\ncsrr %0, 0x780\n.option pop" : "=r"(v));
    return v;
}

static inline void pccr0_start(void)
{
    __asm__ volatile(".option push\n.option arch, +zicsr\ncsrw 0x7A0, %0\ncsrw 0x7A1, %0\n.option pop" ::"r"(1));
}

static inline uint32_t timer(void) { return REG32(TIMER_COUNT); }

static inline void barrier_setup(uint32_t cores)
{
    REG32(EU_BARRIER0 + 0x00) = (1u << cores) - 1;
    REG32(EU_BARRIER0 + 0x0C) = (1u << cores) - 1;
}

static inline void barrier(void) { (void)REG32(EU_BARRIER0 + 0x1C); }

static inline void put(char c) { REG32(0x1A110000u + (core_id() << 3)) = (uint8_t)c; }

static inline void put_dec(uint32_t v)
{
    char b[10];
    int n = 0;
    do {
        b[n++] = (char)('0' + v % 10);
        v /= 10;
    } while (v);
    while (n)
        put(b[--n]);
}

/* "key value\n" */
static inline void report(const char *key, uint32_t v)
{
    while (*key)
        put(*key++);
    put(' ');
    put_dec(v);
    put('\n');
}

static inline void finish(uint32_t code)
{
    REG32(0x1A1040A0u) = 0x80000000u | code;
    for (;;)
        __asm__ volatile("wfi");
}
