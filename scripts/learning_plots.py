#!/usr/bin/env python3
"""Docs figures for docs/LEARNING.md from trainer run folders (metrics.jsonl).

usage: scripts/learning_plots.py OUT.png LABEL=RUN_DIR [LABEL=RUN_DIR ...]
       scripts/learning_plots.py --seeds OUT.png LABEL=RUN_DIR,RUN_DIR,... [LABEL=...]
Plots, per run, the training-window success rate, the policy entropy and the mean return
against environment steps. With --seeds, each LABEL is a setting trained with several seeds:
its training-window success, mean and min–max over the seeds, against environment steps and
against the loop's wall-clock seconds (each run's `wall_s`, interpolated onto a common grid).
Needs matplotlib (pip install matplotlib); the product's own curves (runs/NAME/curve.png) need
nothing.
"""
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def rows(run):
    with open(f"{run}/metrics.jsonl") as f:
        return [json.loads(l) for l in f if l.strip()]


def main():
    out, runs = sys.argv[1], [a.split("=", 1) for a in sys.argv[2:]]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    for label, run in runs:
        r = rows(run)
        x = [m["env_steps"] for m in r]
        ax[0].plot(x, [m["success"] for m in r], label=label)
        ax[1].plot(x, [m["entropy"] for m in r], label=label)
        ax[2].plot(x, [m["reward"] for m in r], label=label)
    for a, t in zip(ax, ["success (last 100 training episodes)", "policy entropy", "mean return"]):
        a.set_title(t)
        a.set_xlabel("env steps")
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=80)


def interp(xs, ys, grid):
    out, j = [], 0
    for g in grid:
        while j + 1 < len(xs) and xs[j + 1] < g:
            j += 1
        if g <= xs[0]:
            out.append(ys[0])
        elif j + 1 >= len(xs):
            out.append(ys[-1])
        else:
            t = (g - xs[j]) / (xs[j + 1] - xs[j])
            out.append(ys[j] + t * (ys[j + 1] - ys[j]))
    return out


def seeds(out, groups):
    fig, ax = plt.subplots(1, 2, figsize=(12, 4))
    for label, dirs in groups:
        runs = [rows(d) for d in dirs.split(",")]
        for a, key in zip(ax, ["env_steps", "wall_s"]):
            curves = [([m[key] for m in r], [m["success"] for m in r]) for r in runs]
            end = min(c[0][-1] for c in curves)
            grid = [end * i / 200 for i in range(201)]
            ys = [interp(x, y, grid) for x, y in curves]
            mean = [sum(v) / len(v) for v in zip(*ys)]
            lo = [min(v) for v in zip(*ys)]
            hi = [max(v) for v in zip(*ys)]
            k = len(runs)
            (line,) = a.plot(grid, mean, label=f"{label} ({k} seed{'s' if k > 1 else ''})")
            a.fill_between(grid, lo, hi, color=line.get_color(), alpha=0.15)
    ax[0].set_xlabel("env steps")
    ax[1].set_xlabel("loop wall-clock (s)")
    for a in ax:
        a.set_title("training-window success (last 100 episodes)")
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=80)


if __name__ == "__main__":
    if sys.argv[1] == "--seeds":
        seeds(sys.argv[2], [a.split("=", 1) for a in sys.argv[3:]])
    else:
        main()
