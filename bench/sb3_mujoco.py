"""Stable-Baselines3 side of BENCHMARKS.md's MuJoCo speed comparison: TD3 (or TD3's "our DDPG")
with the TD3 paper's settings on a Gymnasium MuJoCo task.

Not run by CI. Usage (in a venv with stable-baselines3 and gymnasium[mujoco]):

    python bench/sb3_mujoco.py --env HalfCheetah-v5 --algo td3 --steps 30000 --seed 0

The settings match `trainer train --preset fujimoto [--algo td3]`: 400-300 for actor and
critic (state and action enter the critic together), Adam 1e-3, batch 100, tau 0.005,
gamma 0.99, exploration N(0, 0.1), 10k random start steps, buffer 1e6; TD3 adds target noise
0.2 clipped at 0.5 and policy delay 2 (SB3's TD3 defaults). Prints one JSON line: wall and CPU
seconds of the whole run, wall seconds of the updating part (from the first update on), the
update count, and the return of one deterministic evaluation episode on seed 1e9.
"""

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise


class LearningStarts(BaseCallback):
    """Records the wall time when learning starts."""

    def __init__(self, at):
        super().__init__()
        self.at, self.wall = at, None

    def _on_step(self):
        if self.wall is None and self.num_timesteps >= self.at:
            self.wall = time.perf_counter()
        return True


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--algo", choices=["ddpg", "td3"], default="td3")
    p.add_argument("--steps", type=int, default=30_000)
    p.add_argument("--learning-starts", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    env = gym.make(args.env)
    n = env.action_space.shape[0]
    kwargs = dict(
        learning_rate=1e-3,
        buffer_size=1_000_000,
        learning_starts=args.learning_starts,
        batch_size=100,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(n), 0.1 * np.ones(n)),
        policy_kwargs=dict(net_arch=[400, 300]),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    model = {"ddpg": DDPG, "td3": TD3}[args.algo]("MlpPolicy", env, **kwargs)
    callback = LearningStarts(args.learning_starts)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=callback)
    cpu, end = time.process_time() - cpu0, time.perf_counter()
    eval_env = gym.make(args.env)
    obs, _ = eval_env.reset(seed=1_000_000_000)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, r, term, trunc, _ = eval_env.step(action)
        total += float(r)
        done = term or trunc
    print(json.dumps({
        "env": args.env, "algo": args.algo, "seed": args.seed, "steps": args.steps,
        "wall_s": end - wall0, "cpu_s": cpu,
        "updating_wall_s": end - callback.wall, "updates": args.steps - args.learning_starts,
        "eval_return": total,
    }))


if __name__ == "__main__":
    main()
