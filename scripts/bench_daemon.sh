#!/usr/bin/env bash
# The daemon's speed figures of BENCHMARKS.md ("The daemon"): vfd on TRIDENT bone_200k
# with the simulated robot and the simulated operator driving the whole path, in
# measurement mode, at several rates; then the command-to-state round trip.
#
# Usage: scripts/bench_daemon.sh [rates...]      (default: 1000 2000 3000 4000 5000)
# Needs the TRIDENT data beside the project (../shared/data/trident); real-time
# scheduling is asked for and used where permitted (vfd says when it is not).
set -euo pipefail
cd "$(dirname "$0")/.."
rates=("$@")
[ ${#rates[@]} -gt 0 ] || rates=(1000 2000 3000 4000 5000)
target=${CARGO_TARGET_DIR:-target}
cargo build --release -p vf-daemon --bin vfd --example roundtrip
vfd="$target/release/vfd"
scene=assets/scenes/trident.toml
rt=(--priority 80 --cpu 1 --lock-memory)
for rate in "${rates[@]}"; do
    echo "==> $rate Hz"
    "$vfd" run "$scene" --with-operator --measure --no-record --rate "$rate" "${rt[@]}" \
        --prefix "vf/bench-$rate/" | grep -E "summary|reached|contacts|cycle compute|lateness|resident|records lost"
done
echo "==> round trip at 1000 Hz"
"$vfd" run "$scene" --mode teleop --no-record --prefix vf/bench-rt/ --duration 40 "${rt[@]}" > /dev/null &
daemon=$!
sleep 3
"$target/release/examples/roundtrip" vf/bench-rt/ 20000
kill -INT "$daemon"
wait "$daemon"
