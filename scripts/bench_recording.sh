#!/usr/bin/env bash
# The figures of BENCHMARKS.md "Recording, live view and replay": the 1 kHz control
# cycle on TRIDENT with the operator process, without recording and with recording plus
# the live Foxglove view (a headless viewer subscribed to every channel), interleaved
# A/B so that both see the same machine; then the recording's size and the replay's
# speed. Run it as root on a quiet machine (nothing else building); it needs the
# TRIDENT data beside the project and the .venv of scripts/check.sh.
#
# Usage: scripts/bench_recording.sh [REPEATS] [--busy-wait]
set -euo pipefail
cd "$(dirname "$0")/.."
repeats=${1:-3}
shift || true
extra=("$@")
target=$(cargo metadata --format-version 1 --no-deps |
    python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')
cargo build --release -p vf-daemon --bin vfd
vfd="$target/release/vfd"
scene=assets/scenes/trident.toml
out=$(mktemp -d)
rt=(--priority 80 --cpu 1 --lock-memory)
keep='cycle compute|lateness|overruns|records lost|recording:|foxglove|viewer|reached'

for i in $(seq 1 "$repeats"); do
    echo "==> run $i: no recording"
    "$vfd" run "$scene" --with-operator --measure --no-record "${rt[@]}" "${extra[@]}" \
        --prefix "vf/bench-rec-a$i/" | grep -E "$keep" || true
    echo "==> run $i: recording + live view with a viewer"
    port=$((18700 + i))
    # The viewer keeps off the control thread's CPU, as vfd's own threads and the
    # operator do (a process started from elsewhere is not under vfd's CPU mask; with
    # --busy-wait the control thread has no SCHED_FIFO to preempt it).
    taskset -c 0 .venv/bin/python scripts/foxglove_viewer.py "ws://127.0.0.1:$port" 120 > "$out/viewer$i.txt" &
    viewer=$!
    "$vfd" run "$scene" --with-operator --measure --record "$out/run$i.mcap" \
        --foxglove "127.0.0.1:$port" "${rt[@]}" "${extra[@]}" \
        --prefix "vf/bench-rec-b$i/" | grep -E "$keep" || true
    wait "$viewer" || true
    cat "$out/viewer$i.txt"
done

echo "==> size: cycles, bytes, attachments (the scene's files)"
.venv/bin/python - "$out"/run1.mcap <<'EOF'
import sys
from mcap.reader import make_reader
path = sys.argv[1]
with open(path, "rb") as f:
    r = make_reader(f)
    s = r.get_summary()
    att = sum(a.length for a in s.attachment_indexes)
    span = (s.statistics.message_end_time - s.statistics.message_start_time) * 1e-9
    counts = {s.channels[c].topic: n for c, n in s.statistics.channel_message_counts.items()}
import os
size = os.path.getsize(path)
print(f"{path}: {size / 2**20:.1f} MiB, attachments {att / 2**20:.1f} MiB, span {span:.1f} s, "
      f"{(size - att) / 2**20 / span * 60:.1f} MiB per minute without the attachments; {counts}")
EOF

echo "==> replay speed"
for i in $(seq 1 "$repeats"); do
    "$vfd" replay "$out/run$i.mcap" | tail -2
done
rm -rf "$out"
