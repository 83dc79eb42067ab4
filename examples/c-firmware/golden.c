/*
 * The golden vectors on the board, in C: the embedded policy (policy.c, written by
 * `trainer export --c-array`) acts on every record of the embedded golden-vector file
 * (golden.c) through libddpg_mcu.a, and each action must carry the host's bits. Prints one
 * line, `golden=<matched>/<records> ticks_max=<SysTick ticks of the slowest action>
 * calibration=<instructions>/<ticks>`, and exits 0 only if every action matched.
 */
#include "board.h"
#include "ddpg_mcu.h"
#include "golden.h"
#include "policy.h"

#include <stdalign.h>

static alignas(DDPG_POLICY_ALIGN) uint8_t storage[DDPG_POLICY_SIZE];

/* A line on QEMU's standard output. */
static void print(const char *text) {
    size_t n = 0;
    while (text[n]) {
        n++;
    }
    int out = semihosting_open_tt(1);
    if (out < 0 || semihosting_write(out, text, n) != 0) {
        semihosting_exit(0);
    }
}

/* Appends text at `at`; returns the end. */
static char *put_text(char *at, const char *text) {
    while (*text) {
        *at++ = *text++;
    }
    *at = 0;
    return at;
}

/* Appends text, then v in decimal; returns the end (NUL-terminated). */
static char *put(char *at, const char *text, uint32_t v) {
    at = put_text(at, text);
    char digits[10];
    int k = 0;
    do {
        digits[k++] = (char)('0' + v % 10);
        v /= 10;
    } while (v);
    while (k) {
        *at++ = digits[--k];
    }
    *at = 0;
    return at;
}

int main(void) {
    systick_start();
    uint32_t cal_ticks = 0, cal_instructions = calibrate(&cal_ticks);
    if (ddpg_policy_load(storage, sizeof storage, policy, POLICY_LEN) != DDPG_OK) {
        print("golden=refused\n");
        return 1;
    }
    size_t count = 0, obs_dim = 0, act_dim = 0;
    if (ddpg_golden_info(golden, GOLDEN_LEN, &count, &obs_dim, &act_dim) != DDPG_OK ||
        obs_dim > 64 || act_dim > 8) {
        print("golden=unreadable\n");
        return 1;
    }
    uint32_t matched = 0, ticks_max = 0;
    for (size_t i = 0; i < count; i++) {
        float obs[64], action[8];
        uint32_t bits[8];
        if (ddpg_golden_record(golden, GOLDEN_LEN, i, obs, obs_dim, bits, act_dim) != DDPG_OK) {
            break;
        }
        uint32_t start = systick_now();
        ddpg_error e = ddpg_policy_act(storage, obs, obs_dim, action, act_dim);
        uint32_t spent = systick_span(start, systick_now());
        ticks_max = spent > ticks_max ? spent : ticks_max;
        int same = e == DDPG_OK;
        for (size_t j = 0; j < act_dim; j++) {
            union { float f; uint32_t u; } a = {action[j]};
            same &= a.u == bits[j];
        }
        matched += (uint32_t)same;
    }
    char line[96];
    char *at = put(line, "golden=", matched);
    at = put(at, "/", (uint32_t)count);
    at = put(at, " ticks_max=", ticks_max);
    at = put(at, " calibration=", cal_instructions);
    at = put(at, "/", cal_ticks);
    put_text(at, "\n");
    print(line);
    return matched == count && count > 0 ? 0 : 1;
}
