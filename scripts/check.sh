#!/usr/bin/env bash
# Installs what this machine is missing, then runs every check and test of the project:
# formatting, lints, rustdoc, all Rust tests (unit, integration, doc tests, benchmarks
# run once as tests, examples built), the Python wheel `vfixtures` built with maturin
# and installed in .venv, and the Python tests (fixture generators; the IPC document's
# ctypes layouts against the Rust ones; a client written from docs/ipc.md alone driving
# the daemon `vfd`; the wheel's API, oracles, stubs, doctests, sweeps and a Python
# client driving `vfd`).
#
# Usage: scripts/check.sh            (from anywhere; needs root or sudo only to install
#                                     apt packages that are missing)
# Environment: VF_SKIP_INSTALL=1 skips the install step.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

say() { printf '\n==> %s\n' "$*"; }

if [ "${VF_SKIP_INSTALL:-0}" != 1 ]; then
    say "checking system packages"
    need=()
    command -v cc >/dev/null 2>&1 || need+=(build-essential)
    command -v pkg-config >/dev/null 2>&1 || need+=(pkg-config)
    command -v git >/dev/null 2>&1 || need+=(git)
    command -v python3 >/dev/null 2>&1 || need+=(python3 python3-pip)
    python3 -c 'import venv, ensurepip' >/dev/null 2>&1 || need+=(python3-venv)
    # The experiment report's PNG figures draw their text with this font.
    [ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || need+=(fonts-dejavu-core)
    if ! command -v cargo >/dev/null 2>&1 && [ ! -x "$HOME/.cargo/bin/cargo" ]; then
        need+=(rustup)
    fi
    if [ ${#need[@]} -gt 0 ]; then
        sudo=""
        [ "$(id -u)" = 0 ] || sudo="sudo"
        say "installing with apt: ${need[*]}"
        $sudo apt-get update
        DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y "${need[@]}"
    fi
    export PATH="$HOME/.cargo/bin:$PATH"
    if ! command -v cargo >/dev/null 2>&1; then
        say "installing the stable Rust toolchain with rustup"
        rustup default stable
    fi
    rustup component add rustfmt clippy >/dev/null 2>&1 || true

    say "Python environment (.venv, requirements-dev.txt)"
    if [ ! -x .venv/bin/python ]; then
        python3 -m venv .venv
    fi
    if ! .venv/bin/python -c 'import numpy, scipy, pinocchio, pytest, iceoryx2, mcap, mcap_protobuf, google.protobuf, websockets, maturin, pandas, tqdm, mypy, coal, trimesh, ray, matplotlib' >/dev/null 2>&1; then
        .venv/bin/python -m pip install --quiet --upgrade pip
        .venv/bin/python -m pip install --quiet -r requirements-dev.txt
    fi
fi
export PATH="$HOME/.cargo/bin:$PATH"

say "cargo fmt --check"
cargo fmt --all -- --check

say "cargo clippy (all targets, warnings are errors)"
cargo clippy --workspace --all-targets -- -D warnings

say "rustdoc (warnings are errors)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps

# vf-py is built by maturin below (with the extension-module linking a wheel needs),
# not by cargo test: building it here too would be a second build of the same crate.
say "Rust tests: unit, integration, examples and benchmarks (run once), release profile"
cargo test --release --workspace --exclude vf-py --all-targets

say "Rust doc tests"
cargo test --release --workspace --exclude vf-py --doc

# The Python IPC tests run the daemon and the layout printer. `cargo test --all-targets`
# leaves `vfd` in the target directory (its integration tests need it) but builds the
# examples as tests only, so print_layout is built here, with vfd in the same command
# so that both surely come from this tree (the test step built most of what they need).
# VFD_BIN and VF_PRINT_LAYOUT_BIN point the tests at them, in CARGO_TARGET_DIR if set.
say "building vfd and print_layout for the Python IPC tests"
cargo build --release -p vf-daemon -p vf-sim --bin vfd --bin experiment --example print_layout
target_dir=$(cargo metadata --format-version 1 --no-deps |
    python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')
export VFD_BIN="$target_dir/release/vfd"
export VF_PRINT_LAYOUT_BIN="$target_dir/release/examples/print_layout"
for exe in "$VFD_BIN" "$VF_PRINT_LAYOUT_BIN" "$target_dir/release/experiment"; do
    [ -x "$exe" ] || { echo "missing $exe" >&2; exit 1; }
done

# The wheel, built into the target directory with the same release profile (the
# workspace's crates are already built) and installed in .venv like a user would.
say "building the vfixtures wheel (maturin) and installing it in .venv"
rm -rf "$target_dir/wheels"
.venv/bin/maturin build --release -m crates/vf-py/Cargo.toml --out "$target_dir/wheels"
wheel=$(ls "$target_dir"/wheels/vfixtures-*.whl)
.venv/bin/python -m pip install --quiet --force-reinstall --no-deps "$wheel"
export VF_EXPERIMENT_BIN="$target_dir/release/experiment"

say "Python tests (fixtures reproduced; docs/ipc.md's layouts; a client from docs/ipc.md drives vfd; the vfixtures wheel)"
.venv/bin/python -m pytest -q -rs tests/python

say "all checks passed"
