/*
 * The C API from C, on the host: the golden vectors of a state policy and of a camera policy
 * replayed bit for bit, the control task booted and ticked, and the hostile calls C can make
 * (null, short, misaligned, never-loaded, copied or corrupted inputs), each of which must come
 * back as its error code. Built with AddressSanitizer and UndefinedBehaviorSanitizer by
 * tests/c_host.rs.
 *
 * usage: host_test STATE.policy STATE.golden PENDULUM.config CAMERA.policy CAMERA.golden
 * Prints one line per check group; exits 0 only if every check held.
 */
#include "ddpg_mcu.h"

#include <math.h>
#include <stdalign.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int failures = 0;

#define CHECK(cond, ...)                                                                   \
    do {                                                                                   \
        if (!(cond)) {                                                                     \
            failures++;                                                                    \
            printf("FAIL %s:%d: ", __FILE__, __LINE__);                                   \
            printf(__VA_ARGS__);                                                           \
            printf("\n");                                                                  \
        }                                                                                  \
    } while (0)

#define EXPECT(call, code)                                                                 \
    do {                                                                                   \
        ddpg_error got_ = (call);                                                          \
        CHECK(got_ == (code), "%s gave %d (%s), expected %s", #call, (int)got_,             \
              ddpg_error_message(got_), #code);                                            \
    } while (0)

/* The whole file, in a buffer aligned for the policy's weights. */
static uint8_t *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) {
        printf("cannot open %s\n", path);
        exit(2);
    }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *buf = aligned_alloc(16, ((size_t)n + 15) / 16 * 16);
    if (!buf || fread(buf, 1, (size_t)n, f) != (size_t)n) {
        printf("cannot read %s\n", path);
        exit(2);
    }
    fclose(f);
    *len = (size_t)n;
    return buf;
}

/* Storage as a C program declares it: static, sized and aligned by the header. */
static alignas(DDPG_POLICY_ALIGN) uint8_t policy_storage[DDPG_POLICY_SIZE];
/* Room for any one object, with 16 bytes to misalign it by. */
static alignas(DDPG_CONTROLLER_ALIGN) uint8_t other_storage[DDPG_CONTROLLER_SIZE + DDPG_POLICY_SIZE + 16];
static alignas(DDPG_PIXEL_POLICY_ALIGN) uint8_t camera_storage[DDPG_PIXEL_POLICY_SIZE];
static alignas(DDPG_CONTROLLER_ALIGN) uint8_t controller_storage[DDPG_CONTROLLER_SIZE];

static void state_golden(const uint8_t *policy, size_t policy_len, const uint8_t *golden,
                         size_t golden_len) {
    EXPECT(ddpg_policy_check(policy, policy_len), DDPG_OK);
    EXPECT(ddpg_policy_load(policy_storage, sizeof policy_storage, policy, policy_len), DDPG_OK);
    size_t obs_dim = 0, act_dim = 0, count = 0, g_obs = 0, g_act = 0;
    EXPECT(ddpg_policy_dims(policy_storage, &obs_dim, &act_dim), DDPG_OK);
    EXPECT(ddpg_golden_info(golden, golden_len, &count, &g_obs, &g_act), DDPG_OK);
    CHECK(obs_dim == g_obs && act_dim == g_act && act_dim <= 8 && obs_dim <= 64,
          "dims %zu/%zu against the golden file's %zu/%zu", obs_dim, act_dim, g_obs, g_act);
    size_t matched = 0;
    for (size_t i = 0; i < count && failures == 0; i++) {
        float obs[64], action[8];
        uint32_t bits[8];
        EXPECT(ddpg_golden_record(golden, golden_len, i, obs, obs_dim, bits, act_dim), DDPG_OK);
        EXPECT(ddpg_policy_act(policy_storage, obs, obs_dim, action, act_dim), DDPG_OK);
        int same = 1;
        for (size_t j = 0; j < act_dim; j++) {
            uint32_t b;
            memcpy(&b, &action[j], sizeof b);
            same &= b == bits[j];
        }
        CHECK(same, "golden record %zu: action bits differ", i);
        matched += (size_t)same;
    }
    printf("state policy: %zu of %zu golden actions bit-exact (obs %zu, act %zu, storage %zu B)\n",
           matched, count, obs_dim, act_dim, sizeof policy_storage);
}

static void camera_golden(const uint8_t *policy, size_t policy_len, const uint8_t *golden,
                          size_t golden_len) {
    EXPECT(ddpg_policy_check(policy, policy_len), DDPG_OK);
    EXPECT(ddpg_pixel_policy_load(camera_storage, sizeof camera_storage, policy, policy_len),
           DDPG_OK);
    size_t image_len = 0, act_dim = 0, count = 0, g_obs = 0, g_act = 0;
    EXPECT(ddpg_pixel_policy_dims(camera_storage, &image_len, &act_dim), DDPG_OK);
    EXPECT(ddpg_golden_info(golden, golden_len, &count, &g_obs, &g_act), DDPG_OK);
    CHECK(image_len == g_obs && act_dim == g_act && act_dim <= 8, "camera dims");
    size_t matched = 0;
    for (size_t i = 0; i < count && failures == 0; i++) {
        const uint8_t *image = NULL;
        float action[8];
        uint32_t bits[8];
        EXPECT(ddpg_golden_image(golden, golden_len, i, &image, bits, act_dim), DDPG_OK);
        EXPECT(ddpg_pixel_policy_act(camera_storage, image, image_len, action, act_dim), DDPG_OK);
        uint32_t b;
        memcpy(&b, &action[0], sizeof b);
        CHECK(b == bits[0], "golden image %zu: action bits differ", i);
        matched += b == bits[0];
    }
    printf("camera policy: %zu of %zu golden actions bit-exact (image %zu B, storage %zu B)\n",
           matched, count, image_len, sizeof camera_storage);
}

static void control_task(const uint8_t *policy, size_t policy_len, const uint8_t *config,
                         size_t config_len) {
    EXPECT(ddpg_controller_boot(controller_storage, sizeof controller_storage, policy,
                                policy_len, config, config_len),
           DDPG_OK);
    ddpg_tick t;
    EXPECT(ddpg_controller_tick(controller_storage, NULL, 0, &t), DDPG_OK);
    CHECK((t.status & DDPG_TICK_NO_ESTIMATE) && (t.status & DDPG_TICK_SAMPLE_MISSING),
          "no sample: status %u", t.status);
    size_t acted = 0;
    for (int i = 0; i < 100; i++) {
        double sample[2] = {3.14159 - 0.01 * i, 0.1};
        EXPECT(ddpg_controller_tick(controller_storage, sample, 2, &t), DDPG_OK);
        CHECK(t.command >= t.bounds[0] && t.command <= t.bounds[1], "command %f outside [%f, %f]",
              t.command, t.bounds[0], t.bounds[1]);
        acted += !(t.status & DDPG_TICK_NO_ESTIMATE) && !isnan(t.policy_action);
    }
    CHECK(acted >= 95, "the policy acted on %zu of 100 ticks", acted);
    EXPECT(ddpg_controller_reset(controller_storage), DDPG_OK);
    printf("control task: booted in %zu B, the policy acted on %zu of 100 ticks\n",
           sizeof controller_storage, acted);
}

static void hostile(const uint8_t *policy, size_t policy_len, const uint8_t *golden,
                    size_t golden_len, const uint8_t *config, size_t config_len,
                    const uint8_t *camera, size_t camera_len) {
    int before = failures;
    float obs[3] = {1.0f, 0.0f, 0.5f}, action[1];
    size_t a, b;
    ddpg_tick t;
    /* Null pointers, anywhere. */
    EXPECT(ddpg_policy_check(NULL, 10), DDPG_ERR_NULL_POINTER);
    EXPECT(ddpg_policy_load(NULL, DDPG_POLICY_SIZE, policy, policy_len), DDPG_ERR_NULL_POINTER);
    EXPECT(ddpg_policy_load(policy_storage, DDPG_POLICY_SIZE, NULL, policy_len),
           DDPG_ERR_NULL_POINTER);
    EXPECT(ddpg_policy_act(NULL, obs, 3, action, 1), DDPG_ERR_NULL_POINTER);
    EXPECT(ddpg_policy_dims(NULL, &a, &b), DDPG_ERR_NULL_POINTER);
    EXPECT(ddpg_controller_tick(NULL, NULL, 0, &t), DDPG_ERR_NULL_POINTER);
    EXPECT(ddpg_golden_info(NULL, 0, &a, &a, &b), DDPG_ERR_NULL_POINTER);
    /* The storage size wrong, or misaligned: refused at load and boot, never a crash. */
    EXPECT(ddpg_policy_load(policy_storage, DDPG_POLICY_SIZE - 1, policy, policy_len),
           DDPG_ERR_STORAGE_TOO_SMALL);
    EXPECT(ddpg_controller_boot(controller_storage, DDPG_CONTROLLER_SIZE / 2, policy, policy_len,
                                config, config_len),
           DDPG_ERR_STORAGE_TOO_SMALL);
    EXPECT(ddpg_pixel_policy_load(camera_storage, DDPG_POLICY_SIZE, camera, camera_len),
           DDPG_ERR_STORAGE_TOO_SMALL);
    EXPECT(ddpg_policy_load(other_storage + 4, DDPG_POLICY_SIZE, policy, policy_len),
           DDPG_ERR_MISALIGNED);
    EXPECT(ddpg_controller_boot(other_storage + 8, DDPG_CONTROLLER_SIZE, policy, policy_len,
                                config, config_len),
           DDPG_ERR_MISALIGNED);
    /* Storage never loaded: zeros, or garbage. */
    memset(other_storage, 0, sizeof other_storage);
    EXPECT(ddpg_policy_act(other_storage, obs, 3, action, 1), DDPG_ERR_NOT_LOADED);
    memset(other_storage, 0xA5, sizeof other_storage);
    EXPECT(ddpg_policy_act(other_storage, obs, 3, action, 1), DDPG_ERR_NOT_LOADED);
    EXPECT(ddpg_controller_tick(other_storage, NULL, 0, &t), DDPG_ERR_NOT_LOADED);
    /* A loaded policy copied elsewhere is not loaded there; one kind's storage is not another's. */
    EXPECT(ddpg_policy_load(policy_storage, DDPG_POLICY_SIZE, policy, policy_len), DDPG_OK);
    memcpy(other_storage, policy_storage, DDPG_POLICY_SIZE);
    EXPECT(ddpg_policy_act(other_storage, obs, 3, action, 1), DDPG_ERR_NOT_LOADED);
    EXPECT(ddpg_controller_tick(policy_storage, NULL, 0, &t), DDPG_ERR_NOT_LOADED);
    EXPECT(ddpg_pixel_policy_act(policy_storage, camera, 10, action, 1), DDPG_ERR_NOT_LOADED);
    /* Wrong lengths, non-finite values, misaligned floats. */
    EXPECT(ddpg_policy_act(policy_storage, obs, 2, action, 1), DDPG_ERR_OBSERVATION_LENGTH);
    EXPECT(ddpg_policy_act(policy_storage, obs, 3, action, 2), DDPG_ERR_ACTION_LENGTH);
    obs[1] = NAN;
    EXPECT(ddpg_policy_act(policy_storage, obs, 3, action, 1), DDPG_ERR_NON_FINITE_OBSERVATION);
    obs[1] = 0.0f;
    EXPECT(ddpg_policy_act(policy_storage, (const float *)((const uint8_t *)obs + 1), 2, action, 1),
           DDPG_ERR_MISALIGNED);
    EXPECT(ddpg_policy_act(policy_storage, obs, SIZE_MAX / 2, action, 1), DDPG_ERR_LENGTH);
    /* Corrupted, truncated and foreign files; a failed load leaves the storage unloaded. */
    uint8_t *bad = malloc(policy_len);
    memcpy(bad, policy, policy_len);
    bad[policy_len / 2] ^= 0x10;
    EXPECT(ddpg_policy_check(bad, policy_len), DDPG_ERR_BAD_CRC);
    EXPECT(ddpg_policy_load(policy_storage, DDPG_POLICY_SIZE, bad, policy_len), DDPG_ERR_BAD_CRC);
    EXPECT(ddpg_policy_act(policy_storage, obs, 3, action, 1), DDPG_ERR_NOT_LOADED);
    EXPECT(ddpg_policy_load(policy_storage, DDPG_POLICY_SIZE, policy, policy_len - 7),
           DDPG_ERR_TRUNCATED);
    EXPECT(ddpg_policy_load(policy_storage, DDPG_POLICY_SIZE, config, config_len),
           DDPG_ERR_BAD_MAGIC);
    EXPECT(ddpg_policy_load(policy_storage, DDPG_POLICY_SIZE, camera, camera_len),
           DDPG_ERR_IMAGE_POLICY);
    EXPECT(ddpg_pixel_policy_load(camera_storage, DDPG_PIXEL_POLICY_SIZE, policy, policy_len),
           DDPG_ERR_STATE_POLICY);
    EXPECT(ddpg_controller_boot(controller_storage, DDPG_CONTROLLER_SIZE, policy, policy_len,
                                policy, policy_len),
           DDPG_ERR_DEPLOYMENT);
    EXPECT(ddpg_controller_boot(controller_storage, DDPG_CONTROLLER_SIZE, bad, policy_len, config,
                                config_len),
           DDPG_ERR_BAD_CRC);
    EXPECT(ddpg_controller_reset(controller_storage), DDPG_ERR_NOT_LOADED);
    free(bad);
    /* The sample of the wrong length is refused, the tick not taken. */
    EXPECT(ddpg_controller_boot(controller_storage, DDPG_CONTROLLER_SIZE, policy, policy_len,
                                config, config_len),
           DDPG_OK);
    double sample[3] = {3.0, 0.0, 0.0};
    EXPECT(ddpg_controller_tick(controller_storage, sample, 3, &t), DDPG_ERR_SAMPLE_LENGTH);
    EXPECT(ddpg_controller_tick(controller_storage, sample, 2, NULL), DDPG_ERR_NULL_POINTER);
    /* Golden files: out of range, corrupted. */
    float g_obs[3];
    uint32_t bits[1];
    EXPECT(ddpg_golden_record(golden, golden_len, 1u << 30, g_obs, 3, bits, 1),
           DDPG_ERR_GOLDEN_RANGE);
    EXPECT(ddpg_golden_record(golden, golden_len - 1, 0, g_obs, 3, bits, 1), DDPG_ERR_GOLDEN);
    /* Every code has a message, and so does any other integer. */
    for (int code = -2; code < 64; code++) {
        const char *m = ddpg_error_message(code);
        CHECK(m != NULL && strlen(m) > 0, "no message for %d", code);
    }
    printf("hostile calls: %s\n", failures == before ? "every one refused with its code" : "FAILED");
}

int main(int argc, char **argv) {
    if (argc != 6) {
        printf("usage: %s STATE.policy STATE.golden PENDULUM.config CAMERA.policy CAMERA.golden\n",
               argv[0]);
        return 2;
    }
    size_t policy_len, golden_len, config_len, camera_len, camera_golden_len;
    uint8_t *policy = read_file(argv[1], &policy_len);
    uint8_t *golden = read_file(argv[2], &golden_len);
    uint8_t *config = read_file(argv[3], &config_len);
    uint8_t *camera = read_file(argv[4], &camera_len);
    uint8_t *camera_g = read_file(argv[5], &camera_golden_len);
    state_golden(policy, policy_len, golden, golden_len);
    camera_golden(camera, camera_len, camera_g, camera_golden_len);
    control_task(policy, policy_len, config, config_len);
    hostile(policy, policy_len, golden, golden_len, config, config_len, camera, camera_len);
    free(policy);
    free(golden);
    free(config);
    free(camera);
    free(camera_g);
    printf("%s\n", failures == 0 ? "ok" : "FAILED");
    return failures == 0 ? 0 : 1;
}
