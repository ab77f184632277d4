#!/usr/bin/env bash
# Cold start, as on a fresh machine: builds (not timed), empties Mesa's shader
# cache, then times the showcase's first and last frame and each test binary
# (after the build), and prints one table. Lavapipe compiles the tracing
# shaders on first use in every process, so these are the times a newcomer and
# a CI run on a new machine see.
#
#   bash scripts/cold_start.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/bevy_nlst-target}"
export NODEVICE_SELECT=1
echo "cold_start: building the showcase and the tests (not timed) ..."
cargo build -q --example showcase
cargo test -q --workspace --no-run 2>/dev/null
cache="${XDG_CACHE_HOME:-$HOME/.cache}/mesa_shader_cache"
rm -rf "$cache"
echo "cold_start: emptied $cache"
now() { date +%s.%N; }
seconds() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.0f", b - a }'; }
rows=()
start=$(now)
first=""
last=""
while IFS= read -r line; do
    echo "  $line"
    case "$line" in
        wrote*frame_00.png*) first=$(seconds "$start" "$(now)") ;;
        wrote*frame_*) last=$(seconds "$start" "$(now)") ;;
    esac
done < <(cargo run -q --example showcase 2>/dev/null)
rows+=("| showcase, first frame | ${first:-failed} |" "| showcase, last frame | ${last:-failed} |")
total=0
for target in lib doc nlst $(ls tests/*.rs | xargs -n1 basename | sed 's/\.rs$//'); do
    case "$target" in
        lib) args=(-p bevy_nlst --lib) ;;
        doc) args=(-p bevy_nlst --doc) ;;
        nlst) args=(-p nlst) ;;
        *) args=(--test "$target") ;;
    esac
    echo "cold_start: cargo test ${args[*]} ..."
    t0=$(now)
    cargo test -q "${args[@]}" > /dev/null 2>&1 || { echo "cold_start: cargo test ${args[*]} failed"; exit 1; }
    s=$(seconds "$t0" "$(now)")
    total=$((total + s))
    rows+=("| cargo test ${args[*]} | $s |")
done
rows+=("| all test binaries | $total |")
echo
echo "| what (Mesa's shader cache emptied, after the build) | seconds |"
echo "|---|---|"
printf '%s\n' "${rows[@]}"
