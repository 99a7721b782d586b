#!/usr/bin/env bash
# DD-PPO sync check (CI): 2 MPI ranks, 3 updates of a tiny config on the shipped dataset; after
# every update each rank compares its parameters bit for bit with rank 0's (--check-ddppo-sync)
# and the run fails if any differ. Needs: apt-get install -y libopenmpi-dev openmpi-bin clang libclang-dev
set -euo pipefail
cd "$(dirname "$0")/../../.."
# dev profile and the test build's feature set (`--tests --examples` pulls in the dev-dependency
# features too), so only mpi, ppo and their dependents are rebuilt after the test build (CI time)
cargo build --workspace --bins --tests --examples --features trainer/distributed
runs="target/tmp/ddppo-sync-check"
rm -rf "$runs"
mpirun --allow-run-as-root --oversubscribe -np 2 target/debug/trainer \
  --no-progress --check-ddppo-sync --updates 3 --backend raycast \
  --set runs_dir=\"$runs\" --set run_name=sync \
  --set num_envs=2 --set ppo.num_steps=8 --set ppo.ppo_epoch=2 \
  --set policy.image_size=[36,36] --set camera.width=36 --set camera.height=36 \
  --set policy.hidden=16 --set policy.visual_features=16 \
  --set eval.episodes=0 --set threads=1
echo "ddppo sync check: ok"
