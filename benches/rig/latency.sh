#!/usr/bin/env bash
# The rig's real-time figures, measured on whole runs of the release CLI (criterion cannot time
# a loop that waits for a camera): BENCHMARKS.md's "The rig" table.
#   1. camera loop: 60 fps, 640×480 Y4M through a FIFO from `ipmc rig emulate` (another
#      process), PID on a 5 mm step for 60 s: frame arrival → command written;
#   2. a 1000 fps, 640×480 stream (a clip recorded from the emulator, replayed by
#      `ipmc rig replay`) into `ipmc run --open-loop`: frames dropped;
#   3. laser loop at 1 kHz for 60 s on the host's clock: release jitter, late wakes, misses.
# Usage: bash benches/rig/latency.sh [DURATION_S]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
D=${1:-60}
cargo build --quiet --release -p ipmc-cli
IPMC=target/release/ipmc
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
pick() { python3 -c "import json,sys; s=json.load(open(sys.argv[1])); print(' '.join(f'{k}={eval(\"s\"+k)}' for k in sys.argv[2:]))" "$@"; }

echo "== 1. camera loop, 60 fps 640x480 Y4M through a FIFO, ${D} s"
mkfifo "$W/cam.y4m"
"$IPMC" rig emulate --link "$W/rig" --video "$W/cam.y4m" 2> /dev/null &
"$IPMC" run --drive "serial:$W/rig" --camera "$W/cam.y4m" --reference step:5 --duration "$D" --json 2> /dev/null > "$W/cam.json" || true
wait
pick "$W/cam.json" "['latency_ms']['p50']" "['latency_ms']['p99']" "['latency_ms']['max']" "['deadline_misses']" "['frames']" "['lost_frames']" "['dropped_frames']" "['stop']['reason']"

echo "== 2. 1000 fps 640x480 stream (a clip replayed by ipmc rig replay) into ipmc run --open-loop"
set +o pipefail
"$IPMC" rig emulate --link "$W/rig2" --video - 2> /dev/null | tee "$W/clip.y4m" \
    | "$IPMC" run --drive "serial:$W/rig2" --camera - --open-loop --input sine:0.5:1.5 --duration 4 --rest 0.2 --json > /dev/null 2>&1
"$IPMC" rig replay --fps 1000 --loops 20 "$W/clip.y4m" 2> /dev/null \
    | "$IPMC" run --drive emulate --camera - --open-loop --input sine:0.5:1 --learn 0.3 --rest 0.1 --duration 4 --no-stuck-check --json 2> /dev/null > "$W/k.json" || true
set -o pipefail
pick "$W/k.json" "['frames']" "['dropped_frames']" "['lost_frames']" "['latency_ms']['p99']" "['deadline_misses']" "['stop']['reason']"

echo "== 3. laser loop at 1 kHz on the host's clock, ${D} s"
"$IPMC" run --drive emulate --feedback laser --reference step:2 --duration "$D" --json 2> /dev/null > "$W/laser.json" || true
pick "$W/laser.json" "['jitter_ms']['p50']" "['jitter_ms']['p99']" "['jitter_ms']['max']" "['late_wakes']" "['updates']" "['deadline_misses']" "['latency_ms']['p99']" "['stale_readings']" "['stop']['reason']"
