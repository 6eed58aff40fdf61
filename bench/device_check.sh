#!/bin/bash
# The checks that need a real GPU, prepared as one run for a session that is lent a device
# machine (the device tool: one call, about 15 minutes of device time in all), for the
# performance issue's GPU targets and the reliability issue's cross-adapter and watchdog
# checks (BENCHMARKS.md, RELIABILITY.md):
#   - `gpurad adapters` and nvidia-smi: the card and driver each number goes with;
#   - `bench all` on the GPU: BVH build per million triangles, incoherent and camera Mrays/s,
#     transfer, Jacobi, render, the end-to-end solve, and the obvhs peer on its CPU cores;
#   - `bench scaling` on the GPU: n = 1e3..1e6 on the Cornell box, and 1M and 2.3M triangles
#     at 100,000 elements (the "2.3M-triangle / 100,000-element solve under 2 s" target);
#   - renders of scenes/ written as EXR (twice each: the same adapter must give the same
#     bits), for bench/compare_adapters.sh to compare with lavapipe's renders made here;
#   - one large solve and render with --time-submissions: the longest submission by label
#     (a display GPU's watchdog resets the device past about half a second).
#
# Here, before the call (builds the release binary with the obvhs peer, strips it into
# .devbin/, about 12 MB, and fetches the Vulkan loader's packages into .gl/ as the device
# README says; the device machine has no Rust and no registry):
#     bash bench/device_check.sh --prepare
# On the device machine, through the tool:
#     run(command="bash bench/device_check.sh", carry=[".gl", ".devbin"], timeout_s=560)
# Back here, on the returned folder (files_at):
#     bash bench/compare_adapters.sh FILES_AT/device_check.tar.gz
#
# A smoke test anywhere (lavapipe, small sizes, no loader packages):
#     QUICK=1 ADAPTER=llvmpipe OUT=/tmp/dc BIN=target/release/gpurad bash bench/device_check.sh
# Every step has its own time limit (with the adapter listings 550 s, inside the call's 560), so one
# slow step cannot take the whole call; a step that fails or times out is recorded in the
# log and the run goes on, and the tar is written again after every step, so a call cut off
# at its limit still brings back what had finished.
set -u -o pipefail

if [ "${1:-}" = "--prepare" ]; then
    set -e
    cargo build --release --features obvhs
    mkdir -p .devbin
    strip -o .devbin/gpurad target/release/gpurad
    # Both folders are in .gitignore: they travel only because the call names them in carry.
    mkdir -p .gl /tmp/amd64/partial
    o='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64'
    # shellcheck disable=SC2086 # $o is a list of apt options
    apt-get $o update -qq
    # shellcheck disable=SC2086
    (cd .gl && apt-get $o download libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2)
    du -sh .devbin .gl
    exit 0
fi

OUT=${OUT:?OUT: the folder the results go to (the device tool sets it)}
BIN=${BIN:-.devbin/gpurad}
ADAPTER=${ADAPTER:-NVIDIA}
QUICK=${QUICK:-0}
WORK=$(mktemp -d)
LOG=$OUT/device_check.log
mkdir -p "$OUT" "$WORK/results"
R=$WORK/results

step() { # step NAME LIMIT_S COMMAND...: run it with a time limit, log its status and time
    local name=$1 limit=$2
    shift 2
    local t0 rc
    t0=$(date +%s%N)
    echo "=== $name (limit ${limit} s): $*" | tee -a "$LOG"
    timeout --kill-after=5 "$limit" "$@" >> "$LOG" 2>&1
    rc=$?
    echo "=== $name: exit $rc after $((($(date +%s%N) - t0) / 1000000)) ms" | tee -a "$LOG"
    echo "$name $rc" >> "$R/steps.txt"
    cp "$LOG" "$R/"
    tar -czf "$OUT/device_check.tar.gz" -C "$WORK" results
}

if ls .gl/*.deb > /dev/null 2>&1; then
    for f in .gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
fi
# The NVIDIA driver's Vulkan ICD, where the loader does not find it by itself.
if [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ] && [ -z "${VK_DRIVER_FILES:-}" ]; then
    if ! timeout 15 "$BIN" adapters 2>/dev/null | grep -q "$ADAPTER"; then
        export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
        export __EGL_VENDOR_LIBRARY_FILENAMES=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
    fi
fi

{
    date -u
    uname -a
    nproc
    nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>&1 || true
} > "$R/machine.txt"
step adapters 15 "$BIN" adapters
timeout 15 "$BIN" adapters > "$R/adapters.txt" 2>&1
if ! grep -q "$ADAPTER" "$R/adapters.txt"; then
    echo "no adapter named '$ADAPTER' (gpurad adapters above): nothing else to run" | tee -a "$LOG"
    tar -czf "$OUT/device_check.tar.gz" -C "$WORK" results
    exit 1
fi
A=(--adapter "$ADAPTER")

if [ "$QUICK" = 1 ]; then
    ELEMENTS=200,400
    TRIANGLES=1000,4000
    SWEEP_N=200
    BIG=(--centroids 2000 --width 128)
    SIZE=64
    SUITE=(--quick)
else
    ELEMENTS=1000,10000,100000,1000000
    TRIANGLES=1000000,2300000
    SWEEP_N=100000
    BIG=(--centroids 100000 --width 1024)
    SIZE=256
    SUITE=()
fi

# The renders first: they are small, and the cross-adapter check needs them most.
# Each twice (a and b): the same adapter, options and seed must give the same bits.
render() { # render NAME SCENE OPTIONS...
    local name=$1 scene=$2
    shift 2
    for run in a b; do
        step "render $name $run" 20 "$BIN" "${A[@]}" "scenes/$scene" --out "$R/$name.$run.exr" \
            --width "$SIZE" --seed 3 --quiet --stats "$R/$name.$run.json" "$@"
    done
    echo "$name scenes/$scene --width $SIZE --seed 3 $*" >> "$R/renders.txt"
}
render cornell cornell_box.gltf --spp 4
render cornell_basis cornell_box.gltf --direct basis
render textured textured_room.gltf --spp 4
render sphere_disk sphere_disk.gltf
render cornell_pairwise cornell_box.gltf --transfer pairwise --centroids 800

step "bench all" 140 "$BIN" "${A[@]}" bench all ${SUITE[@]+"${SUITE[@]}"} --json "$R/bench_all.json" --markdown "$R/bench_all.md"
step "bench scaling" 120 "$BIN" "${A[@]}" bench scaling --out "$R/scaling" --elements "$ELEMENTS" \
    --triangles "$TRIANGLES" --triangle-sweep-elements "$SWEEP_N" --size "$((SIZE * 4))"
step "submissions" 45 "$BIN" "${A[@]}" --time-submissions scenes/cornell_box.gltf \
    --out "$R/big.exr" "${BIG[@]}" --stats "$R/big.json"
rm -f "$R/big.exr"

cp "$LOG" "$R/"
tar -czf "$OUT/device_check.tar.gz" -C "$WORK" results
rm -rf "$WORK"
echo "results: $OUT/device_check.tar.gz" | tee -a "$LOG"
