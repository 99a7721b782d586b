#!/usr/bin/env bash
# Interleaved A/B of the trainer loop between two release binaries (docs/bench/trainer.md,
# "Redesign A/B"): ROUNDS rounds, each running A then B for UPDATES updates of the quickstart
# preset on the ray caster with no evaluation, printing each run's `done:` line (env steps/s).
# Per-update time splits are in runs/ab-a/metrics.jsonl and runs/ab-b/metrics.jsonl afterwards.
# Run it on a quiet machine: anything else running makes the numbers noise.
#
#   git worktree add /tmp/wt-old OLD_COMMIT && (cd /tmp/wt-old && cargo build --release -p trainer)
#   cargo build --release -p trainer
#   bash scripts/trainer-ab.sh /tmp/wt-old/target/release/trainer target/release/trainer 5 40
#
# AB_ARGS adds trainer arguments to both sides, e.g. AB_ARGS="--set threads=1"; A_ARGS and
# B_ARGS to one side, so one binary can be set against itself:
#   B_ARGS="--set ppo.data_parallel=2" bash scripts/trainer-ab.sh target/release/trainer target/release/trainer 3 80
set -euo pipefail
A=${1:?usage: trainer-ab.sh A_BIN B_BIN [ROUNDS] [UPDATES]}
B=${2:?usage: trainer-ab.sh A_BIN B_BIN [ROUNDS] [UPDATES]}
ROUNDS=${3:-3}
UPDATES=${4:-40}
cd "$(dirname "$0")/.."
for r in $(seq 1 "$ROUNDS"); do
  for who in a b; do
    bin=$A
    side=${A_ARGS:-}
    if [ "$who" = b ]; then
      bin=$B
      side=${B_ARGS:-}
    fi
    line=$("$bin" --run-name "ab-$who" --overwrite --no-progress --backend raycast \
      --updates "$UPDATES" --set eval.episodes=0 ${AB_ARGS:-} $side 2>&1 | grep '^done:')
    echo "round $r $who: $line"
  done
done
