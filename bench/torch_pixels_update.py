"""One DDPG update of the `pixels` preset's networks in PyTorch, timed, to set beside
`cargo bench -p trainer --bench update -- pixels` (BENCHMARKS.md, "Learning from pixels").

The same networks as the trainer's: actor and critic each behind their own encoder of three
3x3 stride-2 convolutions of 32 filters (64 -> 31 -> 15 -> 7), each followed by batch norm
and ReLU; then batch norm on the 1568 features and two fully connected layers of 200 (batch
norm before the action in the critic, which enters at the second); tanh on the actor's
output. The same update: targets from the target networks (batch statistics, as ours), the
critic's Bellman loss with an L2 penalty of 1e-2 on every weight, the actor's -Q(s, mu(s))
with gradients taken for the actor's parameters only, Adam, Polyak averaging at tau 1e-3.

    /tmp/sb3venv/bin/python bench/torch_pixels_update.py --threads 1
"""

import argparse
import time

import torch
from torch import nn

FRAMES = 9  # 3 stacked RGB frames
SIDE = 64
HIDDEN = 200
BATCH = 16
ACT = 1


def encoder():
    layers, channels = [], FRAMES
    for _ in range(3):
        layers += [nn.Conv2d(channels, 32, 3, stride=2), nn.BatchNorm2d(32), nn.ReLU()]
        channels = 32
    return nn.Sequential(*layers, nn.Flatten())


class Actor(nn.Module):
    def __init__(self):
        super().__init__()
        self.net = nn.Sequential(
            encoder(),
            nn.BatchNorm1d(1568),
            nn.Linear(1568, HIDDEN), nn.BatchNorm1d(HIDDEN), nn.ReLU(),
            nn.Linear(HIDDEN, HIDDEN), nn.BatchNorm1d(HIDDEN), nn.ReLU(),
            nn.Linear(HIDDEN, ACT), nn.Tanh(),
        )

    def forward(self, s):
        return self.net(s)


class Critic(nn.Module):
    def __init__(self):
        super().__init__()
        self.front = nn.Sequential(
            encoder(),
            nn.BatchNorm1d(1568),
            nn.Linear(1568, HIDDEN), nn.BatchNorm1d(HIDDEN), nn.ReLU(),
        )
        self.back = nn.Sequential(
            nn.Linear(HIDDEN + ACT, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, 1)
        )

    def forward(self, s, a):
        return self.back(torch.cat([self.front(s), a], dim=1))


def weights(module):
    return [p for n, p in module.named_parameters() if n.endswith("weight") and p.dim() > 1]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--updates", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    actor, critic = Actor(), Critic()
    actor_t, critic_t = Actor(), Critic()
    actor_t.load_state_dict(actor.state_dict())
    critic_t.load_state_dict(critic.state_dict())
    actor_opt = torch.optim.Adam(actor.parameters(), lr=1e-4)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=1e-3)
    actor_params = list(actor.parameters())
    critic_weights = weights(critic)
    online = actor_params + list(critic.parameters())
    target = list(actor_t.parameters()) + list(critic_t.parameters())
    s = torch.rand(BATCH, FRAMES, SIDE, SIDE)
    s2 = torch.rand(BATCH, FRAMES, SIDE, SIDE)
    a = torch.rand(BATCH, ACT) * 2 - 1
    r = -torch.rand(BATCH, 1)
    done = torch.zeros(BATCH, 1)

    def update():
        with torch.no_grad():
            y = r + 0.99 * (1 - done) * critic_t(s2, actor_t(s2))
        critic_loss = ((critic(s, a) - y) ** 2).mean()
        critic_loss = critic_loss + 0.5 * 1e-2 * sum((w * w).sum() for w in critic_weights)
        critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        critic_opt.step()
        actor_loss = -critic(s, actor(s)).mean()
        grads = torch.autograd.grad(actor_loss, actor_params)
        for p, g in zip(actor_params, grads):
            p.grad = g
        actor_opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(target, online, 1e-3)

    time_updates(
        update, warmup=20, updates=args.updates, threads=args.threads, what=f"batch {BATCH}"
    )


def time_updates(update, warmup, updates, threads, what):
    """Runs `update` `warmup` times, then times `updates` more and prints the mean (shared
    with bench/torch_drq_update.py)."""
    for _ in range(warmup):
        update()
    start = time.perf_counter()
    for _ in range(updates):
        update()
    per_update = (time.perf_counter() - start) / updates
    print(
        f"pytorch {torch.__version__} threads {threads}: "
        f"{per_update * 1e3:.2f} ms per update ({what}, {updates} updates)"
    )


if __name__ == "__main__":
    main()
