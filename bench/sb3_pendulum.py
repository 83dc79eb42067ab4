"""Stable-Baselines3 side of BENCHMARKS.md: DDPG or TD3 on Pendulum-v1 with RL-Zoo's settings.

Not run by CI. Usage (in a venv with stable-baselines3 and gymnasium):

    python bench/sb3_pendulum.py --seed 0 [--algo ddpg|td3] [--threads 1]

Prints one JSON line: the evaluation return over 10 deterministic episodes on seeds
1e9..1e9+9 (the same seeds `trainer eval` uses), CPU and wall seconds of training.
"""

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.noise import NormalActionNoise


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--algo", choices=["ddpg", "td3"], default="ddpg")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--steps", type=int, default=20_000)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    env = gym.make("Pendulum-v1")
    # RL-Zoo hyperparams/ddpg.yml and td3.yml, Pendulum-v1.
    model = {"ddpg": DDPG, "td3": TD3}[args.algo](
        "MlpPolicy",
        env,
        gamma=0.98,
        buffer_size=200_000,
        learning_starts=10_000,
        action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)),
        gradient_steps=1,
        train_freq=1,
        learning_rate=1e-3,
        policy_kwargs=dict(net_arch=[400, 300]),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    cpu0, wall0 = time.process_time(), time.perf_counter()
    model.learn(total_timesteps=args.steps)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    eval_env = gym.make("Pendulum-v1")
    returns = []
    for i in range(10):
        obs, _ = eval_env.reset(seed=1_000_000_000 + i)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = eval_env.step(action)
            total += float(r)
            done = term or trunc
        returns.append(total)
    print(json.dumps({"algo": args.algo, "seed": args.seed, "threads": args.threads,
                      "eval_return_mean": float(np.mean(returns)), "eval_return_std": float(np.std(returns)),
                      "cpu_s": cpu, "wall_s": wall}))


if __name__ == "__main__":
    main()
