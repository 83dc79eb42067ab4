/* What the C firmware needs of the core: Arm semihosting (the link to QEMU's standard input
 * and output, and the exit), SysTick, and the calibration loop. Arm's "Semihosting for
 * AArch32 and AArch64" 2.0; the Armv6-M and Armv7-M architecture manuals for SysTick. */
#ifndef BOARD_H
#define BOARD_H

#include <stddef.h>
#include <stdint.h>

/* Opens ":tt" for reading (QEMU's standard input) or writing (its standard output). */
int semihosting_open_tt(int for_writing);
/* Bytes of buf not read (len: the host closed its side), or -1. */
int semihosting_read(int fd, void *buf, size_t len);
/* Bytes of buf not written (0: all of it). */
int semihosting_write(int fd, const void *buf, size_t len);
/* Ends the program under QEMU: exit status 0 if ok, else 1. */
void semihosting_exit(int ok) __attribute__((noreturn));

/* SysTick as a free-running 24-bit down-counter at the core clock. */
void systick_start(void);
uint32_t systick_now(void);
/* Ticks from `start` to `end` of systick_now, across one wrap. */
static inline uint32_t systick_span(uint32_t start, uint32_t end) {
    return (start - end) & 0x00FFFFFFu;
}

/* Runs 100,000 iterations of a two-instruction loop (subs, bne): its instructions, and the
 * SysTick ticks into *ticks. Under QEMU's -icount their ratio turns ticks into instructions. */
uint32_t calibrate(uint32_t *ticks);

#endif
