#!/usr/bin/env bash
# Runs the cargo-fuzz targets of fuzz/ (nightly Rust and cargo-fuzz needed:
# `rustup toolchain install nightly`, `cargo install cargo-fuzz`), each for
# SECONDS (default 120), seeded with the project's shape and scene files and
# the malformed corpus. A crash leaves its input in fuzz/artifacts/TARGET/.
#
#   bash scripts/fuzz.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-120}"
mkdir -p fuzz/corpus/sdf_text fuzz/corpus/scene_text
cp assets/shapes/*.ron assets/character/*.sdf.ron fuzz/corpus/sdf_text/ 2>/dev/null || true
cp crates/nlst/scenes/*.ron crates/nlst/tests/corpus/*.ron fuzz/corpus/scene_text/
cd fuzz
for target in sdf_text scene_text; do
    echo "fuzz: $target for $seconds s ..." >&2
    cargo +nightly fuzz run -O "$target" -- -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 2>&1 |
        grep -E "^#[0-9]+.*(DONE|pulse)|Done [0-9]+ runs|ERROR|panicked|SUMMARY" | tail -3
done
