#!/usr/bin/env bash
# The device check of issue 19, for a machine with one NVIDIA GPU: runs the carried release
# binaries that scripts/cuda-build.sh built (target/cuda-carry/bins.tar.xz) and prints one
# summary. No cargo, no network, no build on the device. See docs/GPU.md.
#
#   scripts/gpu-check.sh
#
# Steps (each one's log under $OUT or target/gpu-check; a failing step does not stop the rest):
#   1. the CUDA equivalence test (policy forward + backward, CUDA vs CPU), SOCNAV_REQUIRE_CUDA=1
#   2. wgpu on the GPU's Vulkan driver: the render tests that need no ../shared data, with
#      SOCNAV_REQUIRE_GPU_ADAPTER=1 (one readback per batch, agreement with the ray caster)
#   3. timings, end to end, a fixed number of updates each: quickstart on the CPU of the same
#      machine (the baseline: CUDA hidden), quickstart on CUDA with wgpu, paper preset on CUDA
#      with wgpu; steps/s and the time split (render, env, inference, update) from the run's
#      metrics.jsonl, the first update left out as warm-up
#
# Environment (all optional): QUICKSTART_UPDATES (default 6), PAPER_UPDATES (default 3),
# STEP_TIMEOUT_S (default 120, per trainer run; the two test steps get 90 s each, so the worst case stays under the device tool's 600 s), CARRY_DIR (default target/cuda-carry).
set -uo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
cd "$repo"
out=${OUT:-$repo/target/gpu-check}
mkdir -p "$out"
carry=${CARRY_DIR:-$repo/target/cuda-carry}
qs_updates=${QUICKSTART_UPDATES:-6}
paper_updates=${PAPER_UPDATES:-3}
step_timeout=${STEP_TIMEOUT_S:-120}
summary="$out/summary.txt"
: >"$summary"
failed=()
say() { echo "gpu-check: $*" | tee -a "$summary"; }
t_start=$(date +%s)

# --- 0. the binaries, the GPU, the libraries ---------------------------------------------------
[ -f "$carry/bins.tar.xz" ] || { say "FAIL: no $carry/bins.tar.xz (run scripts/cuda-build.sh here first, carry target/cuda-carry)"; exit 1; }
bin=/tmp/socnav-bin
rm -rf "$bin" && mkdir -p "$bin"
xz -dc "$carry/bins.tar.xz" | tar -xf - -C "$bin" || { say "FAIL: cannot unpack $carry/bins.tar.xz"; exit 1; }
say "binaries: $(cd "$bin" && ls | tr '\n' ' ')"
say "gpu: $(nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>&1 | head -1)"
say "cpu: $(nproc) cores"

# CUDA 13 runtime libraries (cuBLAS, cuRAND, NVRTC, cudart): the image's PyTorch wheels hold them
libdirs=$(find /opt /usr/local /usr/lib /usr/lib64 \( -name 'libcublas.so.13' -o -name 'libcurand.so.10' -o -name 'libnvrtc.so.13' \
    -o -name 'libcudart.so.13' -o -name 'libcublasLt.so.13' \) 2>/dev/null | xargs -r -n1 dirname | sort -u | tr '\n' ':')
# the driver's own libcuda.so.1, where the image keeps it off the default path
for d in /usr/local/nvidia/lib64 /usr/local/nvidia/lib; do
    [ -e "$d/libcuda.so.1" ] && libdirs="$libdirs$d:"
done
export LD_LIBRARY_PATH="${libdirs}${LD_LIBRARY_PATH:-}"
missing=$(ldd "$bin/trainer" 2>&1 | grep 'not found' || true)
if [ -n "$missing" ]; then
    say "FAIL: the trainer's libraries are missing: $(echo "$missing" | tr '\n' ' ')"
    exit 1
fi
say "cuda libraries from: ${libdirs:-the default paths}"

# Vulkan: the loader (carried as .gl/*.deb, unpacked by the run command) and NVIDIA's driver
if ! ldconfig -p | grep -q libvulkan.so.1; then
    say "note: no libvulkan.so.1 (carry .gl, see docs/GPU.md): the wgpu steps will fail"
fi
icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
if [ -z "${VK_DRIVER_FILES:-}" ] && [ -f "$icd" ] && ! ls /usr/share/vulkan/icd.d/nvidia* /etc/vulkan/icd.d/nvidia* >/dev/null 2>&1; then
    export VK_DRIVER_FILES=$icd
    export __EGL_VENDOR_LIBRARY_FILENAMES=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
    say "vulkan driver: $icd"
fi

# GPU memory and utilisation once a second, for the whole check
nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv,noheader -l 1 >"$out/nvidia-smi.csv" 2>&1 &
smi_pid=$!
trap 'kill $smi_pid 2>/dev/null' EXIT

# --- 1. CUDA equivalence ---------------------------------------------------------------------
say "step 1: CUDA equivalence test (policy forward + backward, CUDA vs CPU)"
if (cd crates/policy && SOCNAV_REQUIRE_CUDA=1 timeout 90 "$bin/policy-it" cuda:: --nocapture) >"$out/cuda-equivalence.log" 2>&1; then
    say "  ok: $(grep -E 'gradients within tolerance' "$out/cuda-equivalence.log" | tr '\n' ' ')"
else
    failed+=("cuda equivalence")
    say "  FAIL: see cuda-equivalence.log; its end:"
    tail -15 "$out/cuda-equivalence.log" | tee -a "$summary"
fi

# --- 2. wgpu on the GPU ----------------------------------------------------------------------
say "step 2: wgpu render tests on the GPU's Vulkan driver"
# every render test that needs no ../shared data (those read it through a build-time path)
if (cd crates/render && SOCNAV_REQUIRE_GPU_ADAPTER=1 timeout 90 "$bin/render-it" --nocapture \
        readback:: sensor_api:: depth_mask:: agreement::backends_agree_on_a_procedural_house \
        agreement::backends_agree_on_a_textured_wall) >"$out/wgpu.log" 2>&1; then
    say "  ok: $(grep -E '^adapter:|test result' "$out/wgpu.log" | tr '\n' ' ')"
else
    failed+=("wgpu render")
    say "  FAIL: see wgpu.log; its end:"
    tail -15 "$out/wgpu.log" | tee -a "$summary"
fi
render_backend=wgpu
if ! grep -q '^adapter:.*NVIDIA' "$out/wgpu.log"; then
    # the timings still come back, with the ray caster on the CPU cores
    render_backend=raycast
    say "  note: no NVIDIA Vulkan adapter (see wgpu.log); the CUDA timings use the ray caster"
fi

# --- 3. timings -----------------------------------------------------------------------------
runs="$out/runs"
rm -rf "$runs"
# Summarises a run's metrics.jsonl: the mean of every update after the first (warm-up).
summarise() {
    python3 - "$1" <<'EOF'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
rows = [r for r in rows if "time_total_s" in r]
if not rows:
    print("no update rows"); sys.exit(1)
use = rows[1:] if len(rows) > 1 else rows
tot = sum(r["time_total_s"] for r in use)
steps = sum(r["steps_per_s"] * r["time_total_s"] for r in use)
part = lambda k: 100.0 * sum(r[k] for r in use) / tot
rest = 100.0 - part("time_rollout_s") - part("time_update_s")
print(f"{steps / tot:.0f} env steps/s over {len(use)} updates ({steps:.0f} steps, {tot:.1f} s); "
      f"render {part('time_render_s'):.0f}% env {part('time_env_s'):.0f}% "
      f"inference {part('time_inference_s'):.0f}% (rollout {part('time_rollout_s'):.0f}%) "
      f"update {part('time_update_s'):.0f}% other {rest:.0f}%")
EOF
}
# train NAME UPDATES ENV [trainer args...]: ENV is one VAR=VALUE for the run, or ""
train() {
    local name=$1 updates=$2 envspec=$3
    shift 3
    say "step 3: $name: $updates updates (${envspec:+$envspec }$*)"
    local t0
    t0=$(date +%s)
    if env ${envspec:+"$envspec"} timeout "$step_timeout" "$bin/trainer" "$@" --updates "$updates" \
            --no-progress --run-name "$name" --overwrite --set "runs_dir=\"$runs\"" \
            --set eval.at_start=false --set eval.at_end=false >"$out/$name.log" 2>&1; then
        say "  $name: $(summarise "$runs/$name/metrics.jsonl" 2>&1) [wall $(($(date +%s) - t0)) s]"
    else
        local rc=$?
        failed+=("$name")
        say "  FAIL ($name, rc $rc, wall $(($(date +%s) - t0)) s): see $name.log; its end:"
        tail -8 "$out/$name.log" | tee -a "$summary"
        [ -f "$runs/$name/metrics.jsonl" ] && say "  partial: $(summarise "$runs/$name/metrics.jsonl" 2>&1)"
    fi
}
# the baseline: the same binary with CUDA hidden (the policy on the CPU) and the ray caster
train quickstart-cpu "$qs_updates" CUDA_VISIBLE_DEVICES= --preset quickstart --backend raycast
train quickstart-cuda "$qs_updates" "" --preset quickstart --backend "$render_backend"
train paper-cuda "$paper_updates" "" --preset paper --backend "$render_backend"

kill $smi_pid 2>/dev/null
say "gpu memory used at most: $(awk -F', ' '{gsub(/ MiB/, "", $3); if ($3 + 0 > m) m = $3 + 0} END {print m " MiB"}' "$out/nvidia-smi.csv" 2>/dev/null)"
say "total wall: $(( $(date +%s) - t_start )) s"
if [ ${#failed[@]} -gt 0 ]; then
    say "FAILED: ${failed[*]}"
    exit 1
fi
say "all steps passed"
