#!/usr/bin/env python3
"""PyTorch reference for `benches/policy.rs`: the same networks, timed the same way.

Policy `baseline_rgb` (RGB-D, one GRU belief, state attention, Gaussian + value heads) with
either the small Nature-DQN CNN at 64x64 or habitat's ResNet-18 (32 base planes, GroupNorm 16,
2x2 average pool first, 2x2/2 max pool in the stem as in the Rust crate) at 128/224.

  act16       one acting step, batch 16 (no grad)
  train16x32  evaluate 32 steps x 16 envs (GRU loop with mask resets), loss, backward

  quickstart  the trainer's quickstart policy (`proximity_aux`, hidden 64, five beliefs and aux
              heads): act8 = one step of 8 envs, train64x4 = one PPO minibatch pass (64 steps x
              4 envs, aux losses, backward)

Usage: python torch_ref.py THREADS [--full] [--act-only] [CASE...]    (pip install torch numpy)
CASE: quickstart, small64, resnet18_32_128, resnet18_32_224 (default: all; 224 needs --full).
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


class QuickstartPolicy(nn.Module):
    """`proximity_aux` at the trainer's quickstart sizes (hidden = visual = 64): five GRU beliefs
    (CPC|A-4, GID-4, CPC|A-2, Risk, Compass) fused by state attention, and the five aux heads
    with the Rust crate's losses (aux.rs): 20 % of the start steps, k future steps each."""

    def __init__(self, size=64, hidden=64, vis=64, sectors=8):
        super().__init__()
        self.h, self.b = hidden, 5
        self.visual = SmallCnn(4, size, vis)
        self.goal = nn.Linear(3, 32)
        self.prev = nn.Linear(2, 32)
        gin = vis + 64
        self.w_ih = nn.Parameter(torch.randn(self.b * 3 * hidden, gin) * 0.05)
        self.b_ih = nn.Parameter(torch.zeros(self.b * 3 * hidden))
        self.w_hh = nn.Parameter(torch.randn(self.b, hidden, 3 * hidden) * 0.05)
        self.b_hh = nn.Parameter(torch.zeros(self.b, 1, 3 * hidden))
        self.fc_k = nn.Linear(vis + 32, hidden)
        self.fc_a = nn.Linear(hidden, hidden)
        self.mu = nn.Linear(hidden, 2)
        self.std = nn.Linear(hidden, 2)
        self.critic = nn.Linear(hidden, 1)
        # aux heads: (kind, k, out)
        self.specs = [("cpca", 4, 1), ("gid", 4, 2), ("cpca", 2, 1), ("reg", 4, 1), ("reg", 4, sectors)]
        self.aux = nn.ModuleList()
        for kind, k, out in self.specs:
            m = nn.Module()
            if kind == "gid":
                m.traj = nn.GRUCell(vis, 32)
                m.fc1, m.fc2 = nn.Linear(hidden + 32, 32), nn.Linear(32, 2)
            else:
                m.emb = nn.Linear(2, 4)
                m.gru = nn.GRUCell(4, hidden)
                if kind == "cpca":
                    m.fc1, m.fc2 = nn.Linear(hidden + vis, 32), nn.Linear(32, 1)
                else:
                    m.head = nn.Linear(hidden, out)
            self.aux.append(m)

    def evaluate(self, rgb, depth, goal, prev, masks, h, actions, t, n):
        # rgb, depth: (T*N, H, W, C) f32 channels-last as the trainer stores them
        x = torch.cat([rgb, depth], 3).permute(0, 3, 1, 2)
        vis = self.visual(x)
        feat = torch.cat([vis, self.goal(goal)], 1)
        gin = torch.cat([feat, self.prev(prev * masks)], 1)
        gi = (gin @ self.w_ih.t() + self.b_ih).view(t, n, self.b, 3 * self.h).transpose(1, 2)
        m = masks.view(t, 1, n, 1)
        outs = []
        H = self.h
        for s in range(t):
            h = h * m[s]
            gh = torch.baddbmm(self.b_hh, h, self.w_hh)
            g = gi[s]
            r = torch.sigmoid(g[..., :H] + gh[..., :H])
            z = torch.sigmoid(g[..., H:2 * H] + gh[..., H:2 * H])
            nn_ = torch.tanh(g[..., 2 * H:] + r * gh[..., 2 * H:])
            h = nn_ + z * (h - nn_)
            outs.append(h)
        beliefs = torch.stack(outs).transpose(1, 2).reshape(t * n, self.b, H)
        key = self.fc_k(feat)
        w = torch.softmax((beliefs * key[:, None]).sum(-1) / math.sqrt(H), -1)
        fused = self.fc_a((w[..., None] * beliefs).sum(1))
        mean, std = torch.tanh(self.mu(fused)), self.std(fused).clamp(1e-6, 1)
        d = torch.distributions.Normal(mean, std)
        lp, ent = d.log_prob(actions).sum(-1), d.entropy().sum(-1)
        return lp, ent, self.critic(fused), beliefs, vis

    def aux_loss(self, beliefs, vis, actions, risk, compass, t, n, gen):
        total = 0.0
        tn = t * n
        for bi, ((kind, k, out), m) in enumerate(zip(self.specs, self.aux)):
            # start steps with room for k + 1 future steps (the Rust code masks the rest)
            ts = torch.arange(tn - n * (k + 1))
            ts = ts[torch.rand(len(ts), generator=gen) < 0.2]
            M = len(ts)
            seq = lambda d0: torch.cat([ts + n * (j + d0) for j in range(k)])
            h0 = beliefs[ts, bi]
            if kind == "gid":
                v = vis[seq(1)].view(k, M, -1)
                tr, trs = torch.zeros(M, 32), []
                for j in range(k):
                    tr = m.traj(v[j], tr)
                    trs.append(tr)
                xx = torch.cat([h0.repeat(k, 1), torch.cat(trs)], 1)
                pred = torch.tanh(m.fc2(F.relu(m.fc1(xx))))
                total = total + 0.1 * (pred - actions[seq(0)].clamp(-1, 1)).pow(2).mean()
                continue
            gi = m.emb(actions[seq(0)]).view(k, M, -1)
            h, hs = h0, []
            for j in range(k):
                h = m.gru(gi[j], h)
                hs.append(h)
            q = torch.cat(hs)
            if kind == "cpca":
                score = lambda v: m.fc2(F.relu(m.fc1(torch.cat([q, v], 1))))
                neg = vis[torch.randint(0, tn, (k * M,), generator=gen)]
                l = F.softplus(-score(vis[seq(1)])) + F.softplus(score(neg))
                total = total + 0.05 * 0.5 * l.mean()
            else:
                tgt = (risk if out == 1 else compass)[seq(1)]
                pred = torch.sigmoid(m.head(q))
                total = total + 0.05 * (pred - tgt).pow(2).mean()
        return total


def quickstart_inputs(l, size=64):
    return (torch.rand(l, size, size, 3), torch.rand(l, size, size, 1), torch.rand(l, 3),
            torch.rand(l, 2) * 2 - 1, (torch.arange(l) % 50 != 0).float()[:, None])


def quickstart(threads):
    p = QuickstartPolicy()
    gen = torch.Generator().manual_seed(0)
    envs, t, n = 8, 64, 4
    obs = quickstart_inputs(envs)
    with torch.no_grad():
        ms, cpu = timeit(lambda: p.evaluate(*obs, torch.zeros(5, envs, 64), torch.zeros(envs, 2), 1, envs))
    print(f"torch/{threads}t/quickstart/act8 wall_ms {ms:.2f} cpu_ms {cpu:.2f}", flush=True)
    seq = quickstart_inputs(t * n)
    actions = torch.randn(t * n, 2) * 0.5
    risk, compass = torch.rand(t * n, 1), torch.rand(t * n, 8)
    h0 = torch.zeros(5, n, 64)

    def step():
        p.zero_grad(set_to_none=True)
        lp, ent, v, beliefs, vis = p.evaluate(*seq, h0, actions, t, n)
        loss = -lp.mean() + v.pow(2).mean() - 0.01 * ent.mean()
        loss = loss + p.aux_loss(beliefs, vis, actions, risk, compass, t, n, gen)
        loss.backward()

    ms, cpu = timeit(step)
    print(f"torch/{threads}t/quickstart/train64x4 wall_ms {ms:.2f} cpu_ms {cpu:.2f}", flush=True)


def inputs(l, size):
    return (torch.randint(0, 256, (l, 3, size, size), dtype=torch.uint8), torch.rand(l, 1, size, size),
            torch.rand(l, 3), torch.rand(l, 2) * 2 - 1, (torch.arange(l) % 50 != 0).float()[:, None])


def timeit(f, budget_s=3.0, min_iters=5, warmup=2):
    """(median wall ms, mean process CPU ms) per call, after `warmup` warm-up calls."""
    for _ in range(warmup):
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
    print(f"isa torch cpu capability: {torch.backends.cpu.get_cpu_capability()}", flush=True)
    threads = int(sys.argv[1])
    full = "--full" in sys.argv
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    only = [a for a in sys.argv[2:] if not a.startswith("--")]
    if not only or "quickstart" in only:
        quickstart(threads)
    cases = [("small64", "small", 64, True), ("resnet18_32_128", "resnet", 128, True)]
    if full:
        cases.append(("resnet18_32_224", "resnet", 224, True))
    if only:
        cases = [c for c in cases if c[0] in only]
    for label, bb, size, train in cases:
        p = Policy(bb, size)
        n, t = 16, 32
        obs = inputs(n, size)
        h0 = torch.zeros(n, 512)
        with torch.no_grad():
            ms, cpu = timeit(lambda: p.act(obs, h0))
        print(f"torch/{threads}t/{label}/act16 wall_ms {ms:.2f} cpu_ms {cpu:.2f}", flush=True)
        if train and "--act-only" not in sys.argv:
            seq = inputs(t * n, size)
            actions = torch.randn(t * n, 2) * 0.5

            def step():
                p.zero_grad(set_to_none=True)
                lp, v = p.evaluate(seq, h0, actions, t, n)
                (-lp.mean() + v.pow(2).mean()).backward()

            # ResNet steps take seconds: 1 warm-up + 3 iterations, as the Rust bench's `manual`
            heavy = bb == "resnet"
            ms, cpu = timeit(step, 0.0 if heavy else 3.0, 3 if heavy else 5, 1 if heavy else 2)
            print(f"torch/{threads}t/{label}/train16x32 wall_ms {ms:.2f} cpu_ms {cpu:.2f}", flush=True)


if __name__ == "__main__":
    main()
