/*
 * Processor in the loop, in C: the control task of libddpg_mcu.a on the board, driven tick by
 * tick by `firmware-sim run --target qemu:<machine> --firmware <this ELF>` over QEMU's
 * standard input and output, through semihosting. It speaks the Rust `pil` firmware's link
 * (the frames are encoded and decoded by the library's ddpg_link_* functions): Ready with the
 * SysTick calibration, then a boot frame (the policy file and the deployment config, booted
 * as from flash), then per tick the command, the status word and the SysTick ticks that
 * ddpg_controller_tick took.
 */
#include "board.h"
#include "ddpg_mcu.h"

#include <stdalign.h>
#include <string.h>

#ifndef BOOT_BUFFER
#error "BOOT_BUFFER: the board's boot-frame buffer in bytes (deployment::boards)"
#endif

/* The boot frame's buffer holds the policy the controller borrows, so both are static. */
static alignas(16) uint8_t boot_frame[BOOT_BUFFER];
static alignas(DDPG_CONTROLLER_ALIGN) uint8_t controller[DDPG_CONTROLLER_SIZE];

static int host_in, host_out;
/* Bytes read from the host but not yet taken: chunk[taken..filled]. */
static uint8_t chunk[48];
static size_t taken, filled;

static uint8_t read_byte(void) {
    if (taken == filled) {
        int left = semihosting_read(host_in, chunk, sizeof chunk);
        if (left == (int)sizeof chunk) {
            semihosting_exit(1); /* the host closed the link: done */
        }
        if (left < 0 || left > (int)sizeof chunk) {
            semihosting_exit(0);
        }
        taken = 0;
        filled = sizeof chunk - (size_t)left;
    }
    return chunk[taken++];
}

/* One COBS frame through its zero delimiter into buf; 0 if it did not fit (then skipped). */
static size_t read_frame(uint8_t *buf, size_t cap) {
    size_t n = 0;
    int overflow = 0;
    for (;;) {
        uint8_t b = read_byte();
        if (n < cap && !overflow) {
            buf[n++] = b;
        } else {
            overflow = 1;
        }
        if (b == 0) {
            return overflow ? 0 : n;
        }
    }
}

/* The tick frames' buffer, both ways: each frame is decoded (copied out) before its answer is
 * encoded into the same bytes. It holds any target frame, a refused boot's with its message
 * too. One buffer, not two: on the micro:bit's 16 KiB every byte of static data is a byte of
 * stack the boot no longer has. */
static uint8_t link_buf[DDPG_LINK_MAX_TICK_FRAME];

static void send(ddpg_error encoded, size_t n) {
    if (encoded != DDPG_OK || semihosting_write(host_out, link_buf, n) != 0) {
        semihosting_exit(0);
    }
}

static void refuse_frame(ddpg_link_refusal why) {
    size_t n = 0;
    send(ddpg_link_bad_frame((int)why, link_buf, sizeof link_buf, &n), n);
}

/* After a failed boot every frame is refused: the target never drives the actuator. */
static void refuse_forever(void) {
    for (;;) {
        (void)read_frame(link_buf, sizeof link_buf);
        refuse_frame(DDPG_LINK_OUT_OF_ORDER);
    }
}

static int boot(void) {
    size_t len = read_frame(boot_frame, sizeof boot_frame);
    ddpg_host_frame f;
    if (len == 0) {
        refuse_frame(DDPG_LINK_TOO_LONG);
        return 0;
    }
    if (ddpg_link_decode(boot_frame, len, &f) != DDPG_OK) {
        refuse_frame(DDPG_LINK_MALFORMED);
        return 0;
    }
    if (f.kind != DDPG_HOST_BOOT) {
        refuse_frame(DDPG_LINK_OUT_OF_ORDER);
        return 0;
    }
    /* The policy follows a tag and a length in the frame: move it to the buffer's aligned
     * start, as the weights are read with aligned loads. The config follows the policy. */
    const uint8_t *policy = f.policy;
    if ((size_t)(f.config - boot_frame) >= f.policy_len) {
        memmove(boot_frame, f.policy, f.policy_len);
        policy = boot_frame;
    }
    ddpg_error e = ddpg_controller_boot(controller, sizeof controller, policy, f.policy_len,
                                        f.config, f.config_len);
    size_t n = 0;
    send(ddpg_link_booted((int)e, link_buf, sizeof link_buf, &n), n);
    return e == DDPG_OK;
}

int main(void) {
    host_in = semihosting_open_tt(0);
    host_out = semihosting_open_tt(1);
    if (host_in < 0 || host_out < 0) {
        return 1;
    }
    systick_start();
    uint32_t ticks = 0, instructions = calibrate(&ticks);
    size_t n = 0;
    send(ddpg_link_ready(instructions, ticks, link_buf, sizeof link_buf, &n), n);
    if (!boot()) {
        refuse_forever();
    }
    for (;;) {
        size_t len = read_frame(link_buf, sizeof link_buf);
        ddpg_host_frame f;
        if (len == 0) {
            refuse_frame(DDPG_LINK_TOO_LONG);
        } else if (ddpg_link_decode(link_buf, len, &f) != DDPG_OK) {
            refuse_frame(DDPG_LINK_MALFORMED);
        } else if (f.kind == DDPG_HOST_TICK) {
            ddpg_tick t;
            const double *sample = f.has_sample ? f.sample : NULL;
            uint32_t start = systick_now();
            ddpg_error e = ddpg_controller_tick(controller, sample, f.sample_len, &t);
            uint32_t spent = systick_span(start, systick_now());
            if (e != DDPG_OK) {
                refuse_frame(DDPG_LINK_MALFORMED);
            } else {
                send(ddpg_link_tick(&t, spent, link_buf, sizeof link_buf, &n), n);
            }
        } else if (f.kind == DDPG_HOST_RESET) {
            send(ddpg_controller_reset(controller) == DDPG_OK
                     ? ddpg_link_reset(link_buf, sizeof link_buf, &n)
                     : DDPG_ERR_NOT_LOADED,
                 n);
        } else {
            refuse_frame(DDPG_LINK_OUT_OF_ORDER);
        }
    }
}
