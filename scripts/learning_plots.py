#!/usr/bin/env python3
"""Docs figures for docs/LEARNING.md from trainer run folders (metrics.jsonl).

usage: scripts/learning_plots.py OUT.png LABEL=RUN_DIR [LABEL=RUN_DIR ...]
Plots, per run, the training-window success rate, the policy entropy and the mean return
against environment steps. Needs matplotlib (pip install matplotlib); the product's own
curves (runs/NAME/curve.png) need nothing.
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


if __name__ == "__main__":
    main()
