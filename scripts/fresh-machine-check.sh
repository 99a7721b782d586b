#!/usr/bin/env bash
# Runs the README's main-job command inside a minimal Debian chroot that has only what a fresh
# machine has (gcc, libc headers, git, Python, the Rust toolchain) — no Mesa, no Vulkan loader,
# no MPI, no Chromium. Needs root and debootstrap. The repository and the Rust toolchain are
# bind-mounted at the same paths, so cargo reuses an existing release build when there is one.
#
#   sudo scripts/fresh-machine-check.sh [ROOTFS] [-- extra trainer args]
set -euo pipefail
root=${1:-/srv/fresh}
shift || true
[ "${1:-}" = "--" ] && shift
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(dirname "$repo")
if [ ! -x "$root/bin/bash" ]; then
    debootstrap --variant=minbase --include=gcc,libc6-dev,git,ca-certificates,python3 bookworm "$root" http://deb.debian.org/debian
fi
for d in "$work" /root/.rustup /root/.cargo /proc /dev; do
    mkdir -p "$root$d"
    mountpoint -q "$root$d" || mount --bind "$d" "$root$d"
done
trap 'for d in /dev /proc /root/.cargo /root/.rustup "$work"; do umount "$root$d" 2>/dev/null || true; done' EXIT
echo "fresh-machine-check: vulkan loader in rootfs: $(ls "$root"/usr/lib/x86_64-linux-gnu/libvulkan* 2>/dev/null || echo none)"
echo "fresh-machine-check: mpirun in rootfs: $(ls "$root"/usr/bin/mpirun 2>/dev/null || echo none)"
chroot "$root" /usr/bin/env -i HOME=/root PATH=/root/.cargo/bin:/usr/bin:/bin TERM=dumb \
    bash -c "cd '$repo' && cargo run ${PROFILE_FLAG:---release} -p trainer -- $*"
