// RLtools' own Pendulum-v1 TD3, as its src/rl/environments/pendulum/td3/cpu/benchmark.cpp
// configures it (64-64 ReLU actor and critics, batch 100, 100 warm-up steps, 10k steps), with
// the seed from the command line and, after training, one deterministic evaluation of
// EVAL_EPISODES episodes (10 unless defined: what `trainer train --preset tiny --algo td3`
// reports as its final return) with RLtools' own evaluation code. Prints
// `seed return wall_s` (training only).
//
// Built and run by bench/rltools.sh against a pinned RLtools commit.
#include <rl_tools/operations/cpu_mux.h>
#include <rl_tools/nn/optimizers/adam/instance/operations_generic.h>
#include <rl_tools/nn/operations_cpu_mux.h>
#include <rl_tools/nn/layers/td3_sampling/operations_generic.h>
#include <rl_tools/rl/environments/pendulum/operations_cpu.h>
#include <rl_tools/nn_models/mlp/operations_generic.h>
#include <rl_tools/nn_models/sequential/operations_generic.h>
#include <rl_tools/nn/optimizers/adam/operations_generic.h>

#include <rl_tools/rl/algorithms/td3/loop/core/config.h>
#include <rl_tools/rl/loop/steps/evaluation/config.h>
#include <rl_tools/rl/algorithms/td3/loop/core/operations_generic.h>
#include <rl_tools/rl/loop/steps/evaluation/operations_generic.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>

#ifndef EVAL_EPISODES
#define EVAL_EPISODES 10
#endif

namespace rlt = rl_tools;

using DEVICE = rlt::devices::DEVICE_FACTORY<>;
using RNG = DEVICE::SPEC::RANDOM::ENGINE<>;
using T = float;
using TYPE_POLICY = rlt::numeric_types::Policy<T>;
using TI = typename DEVICE::index_t;

using PENDULUM_SPEC = rlt::rl::environments::pendulum::Specification<T, TI, rlt::rl::environments::pendulum::DefaultParameters<T>>;
using ENVIRONMENT = rlt::rl::environments::Pendulum<PENDULUM_SPEC>;
struct LOOP_CORE_PARAMETERS: rlt::rl::algorithms::td3::loop::core::DefaultParameters<TYPE_POLICY, TI, ENVIRONMENT>{
    static constexpr TI STEP_LIMIT = 10000;
    static constexpr TI ACTOR_NUM_LAYERS = 3;
    static constexpr TI ACTOR_HIDDEN_DIM = 64;
    static constexpr TI CRITIC_NUM_LAYERS = 3;
    static constexpr TI CRITIC_HIDDEN_DIM = 64;
};
using LOOP_CORE_CONFIG = rlt::rl::algorithms::td3::loop::core::Config<TYPE_POLICY, TI, RNG, ENVIRONMENT, LOOP_CORE_PARAMETERS>;
// One scheduled evaluation only, at step 0 (an interval past the step limit); the one that
// counts is run by hand after the last step.
using LOOP_EVAL_PARAMETERS = rlt::rl::loop::steps::evaluation::Parameters<TYPE_POLICY, TI, LOOP_CORE_CONFIG, EVAL_EPISODES, 2 * LOOP_CORE_PARAMETERS::STEP_LIMIT>;
using LOOP_CONFIG = rlt::rl::loop::steps::evaluation::Config<LOOP_CORE_CONFIG, LOOP_EVAL_PARAMETERS>;
using LOOP_STATE = LOOP_CONFIG::State<LOOP_CONFIG>;

int main(int argc, char** argv){
    TI seed = argc > 1 ? std::atoi(argv[1]) : 0;
    DEVICE device;
    LOOP_STATE ts;
    rlt::malloc(device);
    rlt::init(device);
    rlt::malloc(device, ts);
    rlt::init(device, ts, seed);
    auto start = std::chrono::steady_clock::now();
    while(!rlt::step(device, ts)){}
    double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    LOOP_STATE::RESULT_TYPE result;
    auto actor = rlt::get_actor(ts);
    rlt::evaluate(device, ts.env_eval, ts.ui, actor, ts.actor_deterministic_evaluation_state, ts.actor_deterministic_evaluation_buffers, ts.evaluation_buffer, result, ts.rng_eval, ts.evaluation_mode);
    std::printf("%u %.2f %.3f\n", (unsigned)seed, (double)result.returns_mean, wall);
    rlt::free(device, ts);
    rlt::free(device);
    return 0;
}
