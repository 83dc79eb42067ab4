"""One update of the `drq` preset's networks in PyTorch, timed, to set beside
`cargo bench -p trainer --bench update -- drq` (BENCHMARKS.md, "Learning from pixels").

The same networks as the trainer's `drq` preset: one encoder of three 3x3 stride-2
convolutions of 32 filters (64 -> 31 -> 15 -> 7) with ReLU, shared by the actor and two
critics; in front of each head DrQ-v2's trunk, 1568 -> 50 with layer norm and tanh; the
actor's head then 50 -> 200 -> 200 -> 1 with ReLU and tanh; each critic's the action joining
the trunk's 50 features, -> 200 -> 200 -> 1. The same update as
DrQ-v2's (Yarats et al. 2021, drqv2.py): both image batches shifted by DrQ-v2's
RandomShiftsAug (pad 4, replicate), the next observation's features from the online encoder
without gradient, the target action from the target actor with clipped noise (0.2, clip 0.3),
the smaller of the two target critics, both critics' squared errors through the encoder, the
actor on the detached features through the first critic, Adam at 1e-4, Polyak averaging of
the targets at 0.01. Batch 256, one action.

    /tmp/sb3venv/bin/python bench/torch_drq_update.py --threads 1
"""

import argparse

import torch
import torch.nn.functional as F
from torch import nn

from torch_pixels_update import time_updates

FRAMES = 9  # 3 stacked RGB frames
SIDE = 64
HIDDEN = 200
FEATURES = 32 * 7 * 7
TRUNK = 50
BATCH = 256
ACT = 1
PAD = 4


class RandomShiftsAug(nn.Module):
    """DrQ-v2's augmentation (drqv2.py), as its authors wrote it."""

    def __init__(self, pad):
        super().__init__()
        self.pad = pad

    def forward(self, x):
        n, c, h, w = x.size()
        padding = tuple([self.pad] * 4)
        x = F.pad(x, padding, "replicate")
        eps = 1.0 / (h + 2 * self.pad)
        arange = torch.linspace(-1.0 + eps, 1.0 - eps, h + 2 * self.pad)[:h]
        arange = arange.unsqueeze(0).repeat(h, 1).unsqueeze(2)
        base_grid = torch.cat([arange, arange.transpose(1, 0)], dim=2)
        base_grid = base_grid.unsqueeze(0).repeat(n, 1, 1, 1)
        shift = torch.randint(0, 2 * self.pad + 1, size=(n, 1, 1, 2), dtype=x.dtype)
        shift *= 2.0 / (h + 2 * self.pad)
        grid = base_grid + shift
        return F.grid_sample(x, grid, padding_mode="zeros", align_corners=False)


def encoder():
    layers, channels = [], FRAMES
    for _ in range(3):
        layers += [nn.Conv2d(channels, 32, 3, stride=2), nn.ReLU()]
        channels = 32
    return nn.Sequential(*layers, nn.Flatten())


def trunk():
    return nn.Sequential(nn.Linear(FEATURES, TRUNK), nn.LayerNorm(TRUNK), nn.Tanh())


def actor_head():
    return nn.Sequential(
        trunk(),
        nn.Linear(TRUNK, HIDDEN), nn.ReLU(),
        nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
        nn.Linear(HIDDEN, ACT), nn.Tanh(),
    )


class CriticHead(nn.Module):
    def __init__(self):
        super().__init__()
        self.front = trunk()
        self.back = nn.Sequential(
            nn.Linear(TRUNK + ACT, HIDDEN), nn.ReLU(),
            nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
            nn.Linear(HIDDEN, 1),
        )

    def forward(self, f, a):
        return self.back(torch.cat([self.front(f), a], dim=1))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--updates", type=int, default=50)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    aug, enc = RandomShiftsAug(PAD), encoder()
    actor, critics = actor_head(), [CriticHead(), CriticHead()]
    actor_t, critics_t = actor_head(), [CriticHead(), CriticHead()]
    actor_t.load_state_dict(actor.state_dict())
    for c, t in zip(critics, critics_t):
        t.load_state_dict(c.state_dict())
    critic_params = list(enc.parameters()) + [p for c in critics for p in c.parameters()]
    critic_opt = torch.optim.Adam(critic_params, lr=1e-4)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=1e-4)
    online = list(actor.parameters()) + [p for c in critics for p in c.parameters()]
    target = list(actor_t.parameters()) + [p for c in critics_t for p in c.parameters()]
    s = torch.rand(BATCH, FRAMES, SIDE, SIDE)
    s2 = torch.rand(BATCH, FRAMES, SIDE, SIDE)
    a = torch.rand(BATCH, ACT) * 2 - 1
    r = -torch.rand(BATCH, 1)
    done = torch.zeros(BATCH, 1)

    def update():
        f = enc(aug(s))
        with torch.no_grad():
            f2 = enc(aug(s2))
            noise = (torch.randn(BATCH, ACT) * 0.2).clamp(-0.3, 0.3)
            a2 = (actor_t(f2) + noise).clamp(-1.0, 1.0)
            q2 = torch.min(critics_t[0](f2, a2), critics_t[1](f2, a2))
            y = r + 0.99 * (1 - done) * q2
        critic_loss = sum(((c(f, a) - y) ** 2).mean() for c in critics)
        critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        critic_opt.step()
        fd = f.detach()
        actor_loss = -critics[0](fd, actor(fd)).mean()
        actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        actor_opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(target, online, 0.01)

    time_updates(
        update, warmup=5, updates=args.updates, threads=args.threads, what=f"drq, batch {BATCH}"
    )


if __name__ == "__main__":
    main()
