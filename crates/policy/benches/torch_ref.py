#!/usr/bin/env python3
"""PyTorch reference for `benches/policy.rs`: the same networks, timed the same way.

Policy `baseline_rgb` (RGB-D, one GRU belief, state attention, Gaussian + value heads) with
either the small Nature-DQN CNN at 64x64 or habitat's ResNet-18 (32 base planes, GroupNorm 16,
2x2 average pool first, 2x2/2 max pool in the stem as in the Rust crate) at 128/224.

  act16       one acting step, batch 16 (no grad)
  train16x32  evaluate 32 steps x 16 envs (GRU loop with mask resets), loss, backward

Usage: python torch_ref.py THREADS [--full]    (pip install torch numpy)
Prints one line per case: `torch/<threads>t/<case> wall_ms <median> cpu_ms <mean process CPU>`.
"""
import math
import statistics
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class SmallCnn(nn.Module):
    def __init__(self, cin, size, out=512):
        super().__init__()
        self.cnn = nn.Sequential(
            nn.Conv2d(cin, 32, 8, 4), nn.ReLU(),
            nn.Conv2d(32, 64, 4, 2), nn.ReLU(),
            nn.Conv2d(64, 32, 3, 1), nn.ReLU())
        with torch.no_grad():
            n = self.cnn(torch.zeros(1, cin, size, size)).numel()
        self.fc = nn.Linear(n, out)

    def forward(self, x):
        return F.relu(self.fc(self.cnn(x).flatten(1)))


class Block(nn.Module):
    def __init__(self, cin, planes, stride, groups):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.GroupNorm(groups, planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.GroupNorm(groups, planes)
        self.down = None
        if stride != 1 or cin != planes:
            self.down = nn.Sequential(nn.Conv2d(cin, planes, 1, stride, bias=False),
                                      nn.GroupNorm(groups, planes))

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


class ResNet18(nn.Module):
    def __init__(self, cin, size, base=32, groups=16, out=512):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, base, 7, 2, 3, bias=False)
        self.bn1 = nn.GroupNorm(groups, base)
        blocks, c = [], base
        for i, m in enumerate([1, 2, 4, 8]):
            for b in range(2):
                blocks.append(Block(c, base * m, 2 if i > 0 and b == 0 else 1, groups))
                c = base * m
        self.blocks = nn.Sequential(*blocks)
        with torch.no_grad():
            fs = self.trunk(torch.zeros(1, cin, size, size)).shape[-1]
        ch = max(1, round(2048 / (fs * fs)))
        self.compress = nn.Sequential(nn.Conv2d(c, ch, 3, 1, 1, bias=False), nn.GroupNorm(1, ch), nn.ReLU())
        self.fc = nn.Linear(ch * fs * fs, out)

    def trunk(self, x):
        x = F.avg_pool2d(x, 2)
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 2)
        return self.blocks(x)

    def forward(self, x):
        return F.relu(self.fc(self.compress(self.trunk(x)).flatten(1)))


class Policy(nn.Module):
    def __init__(self, backbone, size, hidden=512):
        super().__init__()
        self.visual = SmallCnn(4, size) if backbone == "small" else ResNet18(4, size)
        self.goal = nn.Linear(3, 32)
        self.prev = nn.Linear(2, 32)
        self.gru = nn.GRUCell(512 + 32 + 32, hidden)
        self.fc_k = nn.Linear(512 + 32, hidden)
        self.fc_a = nn.Linear(hidden, hidden)
        self.mu = nn.Linear(hidden, 2)
        self.std = nn.Linear(hidden, 2)
        self.critic = nn.Linear(hidden, 1)

    def encode(self, rgb, depth, goal, prev, masks):
        x = torch.cat([rgb.float() / 255.0, depth], 1)
        feat = torch.cat([self.visual(x), self.goal(goal)], 1)
        return feat, torch.cat([feat, self.prev(prev * masks)], 1)

    def heads(self, h, feat):  # h: L, B, H
        key = self.fc_k(feat)
        w = torch.softmax((h * key[:, None]).sum(-1) / math.sqrt(h.shape[-1]), -1)
        fused = self.fc_a((w[..., None] * h).sum(1))
        return torch.tanh(self.mu(fused)), self.std(fused).clamp(1e-6, 1), self.critic(fused)

    def act(self, obs, h):
        feat, x = self.encode(*obs)
        h = self.gru(x, h * obs[4])
        mean, std, value = self.heads(h[:, None], feat)
        a = mean + std * torch.randn_like(std)
        return a, torch.distributions.Normal(mean, std).log_prob(a).sum(-1), value, h

    def evaluate(self, obs, h, actions, t, n):
        feat, x = self.encode(*obs)
        x = x.view(t, n, -1)
        masks = obs[4].view(t, n, 1)
        outs = []
        for s in range(t):
            h = self.gru(x[s], h * masks[s])
            outs.append(h)
        hs = torch.stack(outs).view(t * n, 1, -1)
        mean, std, value = self.heads(hs, feat)
        lp = torch.distributions.Normal(mean, std).log_prob(actions).sum(-1)
        return lp, value


def inputs(l, size):
    return (torch.randint(0, 256, (l, 3, size, size), dtype=torch.uint8), torch.rand(l, 1, size, size),
            torch.rand(l, 3), torch.rand(l, 2) * 2 - 1, (torch.arange(l) % 50 != 0).float()[:, None])


def timeit(f, budget_s=3.0, min_iters=5):
    """(median wall ms, mean process CPU ms) per call, after two warm-up calls."""
    f()
    f()
    times, start, cpu0 = [], time.perf_counter(), time.process_time()
    while len(times) < min_iters or time.perf_counter() - start < budget_s:
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
        if len(times) >= 100:
            break
    cpu = (time.process_time() - cpu0) / len(times)
    return statistics.median(times) * 1e3, cpu * 1e3


def main():
    threads = int(sys.argv[1])
    full = "--full" in sys.argv
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cases = [("small64", "small", 64, True), ("resnet18_32_128", "resnet", 128, True)]
    if full:
        cases.append(("resnet18_32_224", "resnet", 224, True))
    for label, bb, size, train in cases:
        p = Policy(bb, size)
        n, t = 16, 32
        obs = inputs(n, size)
        h0 = torch.zeros(n, 512)
        with torch.no_grad():
            ms, cpu = timeit(lambda: p.act(obs, h0))
        print(f"torch/{threads}t/{label}/act16 wall_ms {ms:.2f} cpu_ms {cpu:.2f}", flush=True)
        if train:
            seq = inputs(t * n, size)
            actions = torch.randn(t * n, 2) * 0.5

            def step():
                p.zero_grad(set_to_none=True)
                lp, v = p.evaluate(seq, h0, actions, t, n)
                (-lp.mean() + v.pow(2).mean()).backward()

            ms, cpu = timeit(step)
            print(f"torch/{threads}t/{label}/train16x32 wall_ms {ms:.2f} cpu_ms {cpu:.2f}", flush=True)


if __name__ == "__main__":
    main()
