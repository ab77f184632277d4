#!/usr/bin/env bash
# The project's two commands, with the set-up they need on a fresh machine:
#
#   ./x showcase [ARGS]   run the showcase (a window with a display, else PNG frames)
#   ./x test [ARGS]       run every test (cargo test --workspace ARGS)
#   ./x setup             only the set-up
#
# Set-up: where no Vulkan driver is installed (a machine without a GPU), it
# installs Debian's software driver, lavapipe (mesa-vulkan-drivers and the
# Vulkan loader), with apt-get as root or through sudo; where that cannot be
# done it says what to install and stops. Both commands share one build, kept
# in $CARGO_TARGET_DIR (default ~/.cache/bevy_nlst-target) so later runs reuse it.
set -euo pipefail
cd "$(dirname "$0")"

export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/bevy_nlst-target}"

say() { echo "x: $*" >&2; }

# Whether a Vulkan loader and at least one driver (ICD) are installed.
have_vulkan() {
    compgen -G "/usr/lib/*/libvulkan.so.1" >/dev/null || compgen -G "/usr/lib*/libvulkan.so.1" >/dev/null ||
        compgen -G "/usr/local/lib*/libvulkan.so.1" >/dev/null || return 1
    local dir
    for dir in /usr/share/vulkan/icd.d /etc/vulkan/icd.d /usr/local/share/vulkan/icd.d; do
        compgen -G "$dir/*.json" >/dev/null && return 0
    done
    [ -n "${VK_ICD_FILENAMES:-}${VK_DRIVER_FILES:-}" ]
}

setup() {
    if ! command -v cargo >/dev/null; then
        say "cargo is missing: install Rust 1.95 or later with rustup (https://rustup.rs), then run this again"
        exit 1
    fi
    if have_vulkan; then
        return 0
    fi
    local packages=(mesa-vulkan-drivers libvulkan1)
    say "no Vulkan driver found: installing the software driver (${packages[*]}) ..."
    local sudo=()
    if [ "$(id -u)" -ne 0 ]; then
        if command -v sudo >/dev/null; then
            sudo=(sudo)
        else
            say "not root and no sudo: install ${packages[*]} (Debian/Ubuntu) or a GPU's Vulkan driver, then run this again"
            exit 1
        fi
    fi
    if ! command -v apt-get >/dev/null; then
        say "no apt-get here: install your distribution's Mesa Vulkan drivers (lavapipe) or a GPU's Vulkan driver, then run this again"
        exit 1
    fi
    "${sudo[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${packages[@]}"
    have_vulkan || { say "the Vulkan driver is still missing after installing ${packages[*]}"; exit 1; }
    say "installed the software Vulkan driver"
}

command="${1:-}"
shift || true
case "$command" in
    setup) setup ;;
    showcase)
        setup
        say "building (a first build of Bevy takes 10 to 15 minutes on 2 cores) and running the showcase ..."
        exec cargo run --example showcase -- "$@"
        ;;
    test)
        setup
        say "building (a first build of Bevy takes 10 to 15 minutes on 2 cores) and running every test ..."
        exec cargo test --workspace "$@"
        ;;
    *)
        sed -n '2,6p' "$0" | sed 's/^# \{0,1\}//'
        exit 2
        ;;
esac
