#!/usr/bin/env bash
# The frame budget's GPU rows on a machine lent by the `device` tool: an
# NVIDIA GPU with its driver, but no network, no Rust and perhaps no Vulkan
# loader. So the benchmark is built here and carried there.
#
#   bash scripts/device_frame_budget.sh prepare      # here: build and pack .device/
#   bash scripts/device_frame_budget.sh run [ARGS]   # there: unpack and run
#
# `prepare` builds the frame_budget example in release, strips and compresses
# it into .device/ (ignored by git, about 25 MB) beside the Vulkan loader's
# Debian package. Then one call of the device tool does the rest:
#
#   run(command="bash scripts/device_frame_budget.sh run", carry=[".device"], timeout_s=420)
#
# `run` unpacks the loader (dpkg -x into /, as the device tool's README says),
# points it at the NVIDIA driver's ICD where no ICD is installed, and runs the
# GPU rows at 256² (the size of the lavapipe figures) and at 1024², each
# timed by timestamp queries, then the CPU rows (`--quick`, at most 150 s);
# ARGS, if given, replace those runs' options.
# Logs and CSVs go to $OUT (the device tool brings them back), else
# out/device.
set -euo pipefail
cd "$(dirname "$0")/.."
pack=.device

prepare() {
    export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/bevy_nlst-target}"
    echo "device_frame_budget: building frame_budget (release) ..." >&2
    cargo build -q --release --example frame_budget
    rm -rf "$pack"
    mkdir -p "$pack/debs"
    strip -o "$pack/frame_budget" "$CARGO_TARGET_DIR/release/examples/frame_budget"
    gzip -9 "$pack/frame_budget"
    # The Vulkan loader, downloaded for amd64 whatever this machine is.
    local lists=/tmp/device_frame_budget_apt
    mkdir -p "$lists/partial"
    local o=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 "-oDir::State::Lists=$lists")
    apt-get "${o[@]}" update -qq
    (cd "$pack/debs" && apt-get "${o[@]}" download libvulkan1 >/dev/null)
    du -sh "$pack" >&2
    echo "device_frame_budget: packed $pack; now call the device tool:" >&2
    echo "  run(command=\"bash scripts/device_frame_budget.sh run\", carry=[\"$pack\"], timeout_s=420)" >&2
}

run() {
    local out="${OUT:-out/device}"
    mkdir -p "$out"
    [ -f "$pack/frame_budget.gz" ] || { echo "no $pack/frame_budget.gz: run 'prepare' here first and carry $pack" >&2; exit 1; }
    for f in "$pack"/debs/*.deb; do dpkg -x "$f" /; done
    ldconfig
    local icd
    if ! compgen -G "/usr/share/vulkan/icd.d/*.json" >/dev/null && ! compgen -G "/etc/vulkan/icd.d/*.json" >/dev/null; then
        for icd in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /usr/share/nvidia/nvidia_icd.json; do
            if [ -f "$icd" ]; then
                export VK_DRIVER_FILES="$icd"
                break
            fi
        done
    fi
    gzip -dc "$pack/frame_budget.gz" >/tmp/frame_budget
    chmod +x /tmp/frame_budget
    nvidia-smi --query-gpu=name,driver_version,clocks.sm --format=csv >"$out/gpu.txt" 2>&1 || true
    if [ "$#" -gt 0 ]; then
        /tmp/frame_budget --out "$out" "$@" 2>&1 | tee "$out/frame_budget.log"
        return
    fi
    local size
    for size in 256 1024; do
        mkdir -p "$out/$size"
        echo "device_frame_budget: the GPU rows at ${size}x${size} ..." >&2
        /tmp/frame_budget --out "$out/$size" --gpu-only --size "$size" --repeats 15 2>&1 | tee "$out/$size/frame_budget.log"
    done
    # Then the CPU rows on that machine's CPU, beside a real GPU (the render
    # world's encoding and uploads as a game there would pay them), cut
    # short rather than lose the GPU rows' files to the call's time limit.
    mkdir -p "$out/cpu"
    echo "device_frame_budget: the CPU rows (--quick) ..." >&2
    timeout 150 /tmp/frame_budget --out "$out/cpu" --cpu-only --quick 2>&1 | tee "$out/cpu/frame_budget.log" || true
}

case "${1:-}" in
    prepare) prepare ;;
    run) shift; run "$@" ;;
    *) sed -n '2,20p' "$0" >&2; exit 2 ;;
esac
