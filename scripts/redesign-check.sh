#!/usr/bin/env bash
# Same seed, same outputs, before and after a refactor (issue 15, docs/REDESIGN.md).
#
#   scripts/redesign-check.sh record DIR    build trainer + evaluator (dev profile), run the
#                                            reference commands, keep their outputs in DIR
#   scripts/redesign-check.sh compare A B   compare two recorded DIRs; exit 1 on any difference
#
# The runs always happen in target/tmp/redesign-check (so paths stored in checkpoints and
# reports are the same for every recording) and are then copied to DIR. What is compared:
# - trainer metrics rows (metrics.jsonl) without the wall-clock columns: steps_per_s, wall_s,
#   time_* (render, env, inference, update, rollout, total);
# - eval.jsonl (the before/after evaluations of a run), config.toml;
# - checkpoint files (main and rank files): sha256 of their tensor bytes and of their header
#   as canonical JSON (sorted keys: safetensors writes its metadata map in hash order, which
#   differs between two saves of the same content), the main file's one wall-clock value
#   (`wall_s` in its metadata) zeroed;
# - the evaluator's metrics.json and trajectories.jsonl (scripted agents and a checkpoint).
set -euo pipefail
cd "$(dirname "$0")/.."

normalise_ckpt() { # FILE: sha256 of the tensor bytes + canonical header (wall_s zeroed)
  python3 - "$1" <<'EOF'
import hashlib, json, sys
b = open(sys.argv[1], "rb").read()
n = int.from_bytes(b[:8], "little")
head = json.loads(b[8:8 + n])
meta = head.get("__metadata__", {})
if "meta" in meta:
    m = json.loads(meta["meta"])
    if "wall_s" in m:
        m["wall_s"] = 0
    meta["meta"] = json.dumps(m, sort_keys=True)
canon = json.dumps(head, sort_keys=True).encode()
print(hashlib.sha256(canon + b"\n" + b[8 + n:]).hexdigest())
EOF
}

record() {
  local out=$1
  rm -rf "$out"
  mkdir -p "$out"
  cargo build -p trainer -p evaluator --bins
  local work="target/tmp/redesign-check"
  rm -rf "$work"
  mkdir -p "$work"
  local T=target/debug/trainer E=target/debug/evaluator
  local tiny=(--no-progress --backend raycast --model proximity_aux
    --set runs_dir=\"$work/runs\"
    --set ppo.num_steps=8 --set ppo.ppo_epoch=2 --set ppo.num_mini_batch=1
    --set policy.image_size=[36,36] --set camera.width=36 --set camera.height=36
    --set policy.hidden=16 --set policy.visual_features=16
    --set eval.episodes=3 --set eval.at_start=true --set eval.at_end=true
    --set checkpoint_interval=2 --set keep_checkpoints=0 --set threads=1)
  # seq: 2 environments, sequential rollout, 3 updates (16 steps each) and both evaluations
  $T "${tiny[@]}" --set run_name=\"seq\" --set num_envs=2 --total-steps 48 > "$out/seq.stdout"
  # ovl: 3 environments overlapped in two groups (2 + 1), 2 updates (24 steps each)
  $T "${tiny[@]}" --set run_name=\"ovl\" --set num_envs=3 --set overlap_rollout=true \
    --total-steps 48 > "$out/ovl.stdout"
  # res: 2 updates, stop, resume for 2 more (restore replays each environment's episode)
  $T "${tiny[@]}" --set run_name=\"res\" --set num_envs=2 --total-steps 64 --updates 2 \
    > "$out/res1.stdout"
  $T --no-progress --resume "$work/runs/res" > "$out/res2.stdout"
  # evaluator: scripted agents, and the seq run's last checkpoint (renders depth)
  $E --quiet --agent oracle --agent random --split test --episodes 4 --seeds 2 \
    --out "$work/ev-scripted" > "$out/ev-scripted.stdout"
  $E --quiet --checkpoint "$work/runs/seq/checkpoints/ckpt-000003.safetensors" \
    --backend raycast --split test --episodes 3 --seeds 1 --num-envs 2 \
    --out "$work/ev-ckpt" > "$out/ev-ckpt.stdout"
  for r in seq ovl res; do
    mkdir -p "$out/$r"
    cp "$work/runs/$r/metrics.jsonl" "$work/runs/$r/eval.jsonl" "$work/runs/$r/config.toml" \
      "$out/$r/"
    jq -c 'del(.steps_per_s, .wall_s) | with_entries(select(.key | startswith("time_") | not))' \
      "$work/runs/$r/metrics.jsonl" > "$out/$r/metrics.rows"
    for f in "$work/runs/$r"/checkpoints/ckpt-*.safetensors; do
      local name
      name=$(basename "$f")
      echo "$(normalise_ckpt "$f")  $r/$name"
    done >> "$out/checkpoints.sha256"
  done
  for e in ev-scripted ev-ckpt; do
    mkdir -p "$out/$e"
    cp "$work/$e/metrics.json" "$work/$e/trajectories.jsonl" "$out/$e/"
  done
  (cd "$out" && sha256sum ./*/metrics.rows ./*/eval.jsonl ./*/config.toml ./ev-*/metrics.json \
    ./ev-*/trajectories.jsonl) > "$out/outputs.sha256"
  cat "$out/checkpoints.sha256" "$out/outputs.sha256"
}

compare() {
  local a=$1 b=$2 bad=0
  for f in checkpoints.sha256 outputs.sha256; do
    if diff -u "$a/$f" "$b/$f"; then
      echo "same: $f ($(wc -l < "$a/$f") files)"
    else
      bad=1
    fi
  done
  if [ "$bad" = 0 ]; then
    echo "redesign check: identical"
  else
    echo "redesign check: DIFFERENT" >&2
    exit 1
  fi
}

case ${1:-} in
  record) record "${2:?usage: $0 record DIR}" ;;
  compare) compare "${2:?usage: $0 compare A B}" "${3:?usage: $0 compare A B}" ;;
  *) echo "usage: $0 record DIR | compare A B" >&2; exit 2 ;;
esac
