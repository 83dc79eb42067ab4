/*
 * A policy and a deployment config compiled in as C arrays (`trainer export --c-array`,
 * `firmware-sim bundle --c-array`): the control task boots from them in place and ticks.
 * Built by tests/c_host.rs; exits 0 only if every check held.
 */
#include "ddpg_mcu.h"
#include "pendulum.config.h"
#include "pendulum.policy.h"

#include <stdalign.h>
#include <stdio.h>

static alignas(DDPG_CONTROLLER_ALIGN) uint8_t controller[DDPG_CONTROLLER_SIZE];

int main(void) {
    if ((uintptr_t)pendulum_policy % 16 != 0) {
        printf("FAIL: the policy array is not aligned\n");
        return 1;
    }
    ddpg_error e = ddpg_controller_boot(controller, sizeof controller, pendulum_policy,
                                        PENDULUM_POLICY_LEN, pendulum_config, PENDULUM_CONFIG_LEN);
    if (e != DDPG_OK) {
        printf("FAIL: boot: %s\n", ddpg_error_message(e));
        return 1;
    }
    double sample[2] = {3.14159, 0.0};
    ddpg_tick t;
    e = ddpg_controller_tick(controller, sample, 2, &t);
    if (e != DDPG_OK || (t.status & DDPG_TICK_NO_ESTIMATE)) {
        printf("FAIL: tick: %s, status %u\n", ddpg_error_message(e), t.status);
        return 1;
    }
    printf("embedded: booted from %u + %u compiled-in bytes, command %.6f\n",
           (unsigned)PENDULUM_POLICY_LEN, (unsigned)PENDULUM_CONFIG_LEN, t.command);
    return 0;
}
