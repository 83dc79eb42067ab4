/* The core's side of the C firmware: the vector table, the reset handler (data, bss, the FPU),
 * semihosting, SysTick. */
#include "board.h"

int main(void);

extern uint32_t _data_start, _data_end, _data_load, _bss_start, _bss_end, _stack_top;

void reset_handler(void) {
    uint32_t *src = &_data_load;
    for (uint32_t *dst = &_data_start; dst < &_data_end;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_bss_start; dst < &_bss_end;) {
        *dst++ = 0;
    }
#if defined(__ARM_FP)
    /* CPACR: full access to CP10 and CP11, before any floating-point instruction. */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm volatile("dsb\n isb" ::: "memory");
#endif
    semihosting_exit(main() == 0);
}

/* Any fault or unexpected exception ends the run as a failure. */
static void fault_handler(void) { semihosting_exit(0); }

__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(&_stack_top), reset_handler, fault_handler, fault_handler,
    fault_handler, fault_handler, fault_handler, 0, 0, 0, 0, fault_handler, fault_handler, 0,
    fault_handler, fault_handler,
};

enum { SYS_OPEN = 0x01, SYS_WRITE = 0x05, SYS_READ = 0x06, SYS_EXIT = 0x18 };

static int semihost(int op, const void *arg) {
    register int r0 __asm("r0") = op;
    register const void *r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

int semihosting_open_tt(int for_writing) {
    /* Mode 0 is "r" and 4 "w"; the name's length without its NUL. */
    const uint32_t args[3] = {(uint32_t)":tt", for_writing ? 4u : 0u, 3u};
    return semihost(SYS_OPEN, args);
}

int semihosting_read(int fd, void *buf, size_t len) {
    const uint32_t args[3] = {(uint32_t)fd, (uint32_t)buf, (uint32_t)len};
    return semihost(SYS_READ, args);
}

int semihosting_write(int fd, const void *buf, size_t len) {
    const uint32_t args[3] = {(uint32_t)fd, (uint32_t)buf, (uint32_t)len};
    return semihost(SYS_WRITE, args);
}

void semihosting_exit(int ok) {
    /* ADP_Stopped_ApplicationExit, or ADP_Stopped_RunTimeErrorUnknown: AArch32 passes the
     * reason itself, not a block. */
    semihost(SYS_EXIT, (const void *)(ok ? 0x20026u : 0x20023u));
    for (;;) {
        __asm volatile("bkpt 0");
    }
}

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

void systick_start(void) {
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 0x5u; /* enabled, core clock, no interrupt */
}

uint32_t systick_now(void) { return SYST_CVR; }

uint32_t calibrate(uint32_t *ticks) {
    uint32_t n = 100000u;
    uint32_t start = systick_now();
    __asm volatile(".syntax unified\n1: subs %0, %0, #1\n bne 1b" : "+l"(n));
    *ticks = systick_span(start, systick_now());
    return 2u * 100000u;
}
